"""Hardware adapters (Kinova Gen3, RealSense D415). Not implemented yet."""
