"""The numpy truth of the simulator: robot kinematics and the pinhole camera, written
independently of the derivation (they are the plant, and an oracle in the tests)."""
