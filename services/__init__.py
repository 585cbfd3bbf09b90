"""Station processes, the real-time loop, the Zenoh link with delay emulation, and the CLI."""
