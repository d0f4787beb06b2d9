"""ev2hands.predict."""
