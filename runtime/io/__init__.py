"""Files in and out: run folders, figures, the simulate/scenario commands."""
