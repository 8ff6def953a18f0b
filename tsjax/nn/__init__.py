"""Pure-JAX neural-network pieces: layers, ResNet-18, handwritten optimizers, checkpoints."""

from tsjax.nn import checkpoint, layers, optim, resnet

__all__ = ["checkpoint", "layers", "optim", "resnet"]
