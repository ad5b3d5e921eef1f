"""The paper's experiments as library code (``cortex experiment NAME`` runs them)."""
