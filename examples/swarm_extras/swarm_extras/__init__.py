"""Example plug-ins for quad-formation (its docs/extending.md walks through them)."""
