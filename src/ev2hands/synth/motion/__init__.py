"""Motion stage: procedural actions, subjects and splits, InterHand2.6M tracks, interpolation."""
