"""Cross-process device transport: the cell's device states and commands as seqlock records in shared memory.

The sim process runs a ``ShmCellServer`` that owns one POSIX shared-memory segment (``/dev/shm/NAME``);
drivers in other processes attach ``ShmArm`` / ``ShmGripper`` / ``ShmFTSensor`` / ``ShmCameras`` by
that name and use them exactly as the in-process devices. Every record has a single writer (the
server for states and frames, one driver per command record) and any number of readers; a reader
never returns a torn sample (see ``SeqlockRecord``). The layouts are in ``facet0_sim.devices.layout``;
the protocol and the lifetime rules are in docs/devices.md.
"""
