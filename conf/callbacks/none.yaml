# No callbacks (no checkpoints: testing uses the final weights).
{}
