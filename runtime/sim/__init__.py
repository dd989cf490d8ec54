"""The closed-loop driver: integrator, monitors, gain rules, the logged trajectory."""
