"""ev2hands.synth."""
