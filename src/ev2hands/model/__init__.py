"""ev2hands.model."""
