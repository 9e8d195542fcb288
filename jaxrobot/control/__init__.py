"""Controllers: robot-agnostic (init, step) pairs."""
