"""The former home of the neural OR, now :mod:`sb3_imagine.reward.neural_or` (``python -m sb3_imagine.reward.neural_or``
regenerates its weights); kept so that code importing from this module's path still works."""

from sb3_imagine.reward.neural_or import NEURAL_OR_PATH, NeuralOR, neural_or_accuracy, pretrained_neural_or, train_neural_or

__all__ = ["NEURAL_OR_PATH", "NeuralOR", "neural_or_accuracy", "pretrained_neural_or", "train_neural_or"]
