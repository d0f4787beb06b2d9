"""Tests of ev2hands.model."""
