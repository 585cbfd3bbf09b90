"""The test bed the suite and ``teleop bench`` share: real rigs started for real (free ports, own rig
names), network namespaces as two hosts, the secure set-up, fault and scenario probes, and the
adversarial attacks. It runs from a checkout (it starts ``python -m services.cli`` there and uses
``deploy/``); nothing in the stations imports it."""
