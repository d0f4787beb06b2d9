# No logger (metrics.json and test_predictions.npz are still written).
{}
