"""ev2hands.report."""
