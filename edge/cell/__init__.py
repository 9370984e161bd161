"""The cell: the daemon a plant runs (state machine, interlocks, journal, motion planning, simulation)."""
