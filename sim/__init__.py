"""The simulation handler (PyBullet mirror of the graph). Not implemented yet."""
