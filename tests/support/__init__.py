"""Test support: fakes of what the project talks to (a DAQ card, a viser client). The rigs and probes
the suite starts are in services/testbed, shared with `teleop bench`."""
