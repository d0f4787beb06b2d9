# No training augmentation.
{}
