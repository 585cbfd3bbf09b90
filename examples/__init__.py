"""Examples: a DAQ plant driver (``--plant daq-example``) and a protocol client."""
