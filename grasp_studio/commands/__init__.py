"""Command-line entry points: thin wiring of the stages, one module per area."""
