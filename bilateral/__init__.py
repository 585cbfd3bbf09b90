"""The control science of force-sensorless bilateral APAM teleoperation, as a pure library.

Plant models, observers (AFOB, NDO, RTOB), controllers (FNTSMC, TSMC, PID), the impedance filter,
environment and operator models, scenarios, metrics and the lock-step simulator. Imports only
numpy, scipy and the standard library's pure modules: no clocks, I/O, threads or printing.
"""
