"""Examples: controllers (importable as ``examples.controllers.<name>``) and a standalone agent."""
