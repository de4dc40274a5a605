"""The tiny model sizes the tests train in seconds, as command-line flags (one list per model family)."""

WM_FLAGS = [
    "--model.encoder.image-size", "32", "--model.encoder.width", "32", "--model.encoder.depth", "1", "--model.encoder.heads", "2",
    "--model.width", "32", "--model.heads", "2", "--model.ffn", "64", "--model.horizon", "8",
    "--model.predictor-layers", "1", "--model.discriminator-layers", "1", "--model.action-hidden", "32",
    "--data.counterfactuals", "3", "--train.batch-size", "8", "--train.workers", "0",
]
