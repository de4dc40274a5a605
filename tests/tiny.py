"""The tiny model sizes the tests train in seconds, as command-line flags (one list per model family)."""

WM_FLAGS = [
    "--model.encoder.image-size", "32", "--model.encoder.width", "32", "--model.encoder.depth", "1", "--model.encoder.heads", "2",
    "--model.width", "32", "--model.heads", "2", "--model.ffn", "64", "--model.horizon", "8",
    "--model.predictor-layers", "1", "--model.discriminator-layers", "1", "--model.action-hidden", "32",
    "--data.counterfactuals", "3", "--train.batch-size", "8", "--train.workers", "0",
]


class FunctionObjective:
    """A toy test's loss function ``fn(model, batch) → (loss, logs)`` as the trainer's objective
    (``loss(batch)``), so the trainer's own tests can crash, record or check inside the loss."""

    def __init__(self, model, fn):
        self.model, self.fn = model, fn

    def loss(self, batch):
        return self.fn(self.model, batch)


def fit(cfg, model, dataset, fn, **kwargs):
    """``lwmnav.train.trainer.train`` of ``model`` against the loss function ``fn``."""
    from lwmnav.train.trainer import train

    return train(cfg, model, dataset, objective=FunctionObjective(model, fn), **kwargs)
