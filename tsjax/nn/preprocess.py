"""Image preprocessing shared by the networks: pixel range and ImageNet normalisation.

The scorer Ψθ and the policy networks take RGB normalised with the ImageNet channel
statistics that torchvision's pretrained ResNet-18 was trained with, so a pretrained
backbone (``tsjax.nn.resnet.from_torchvision``) sees the input it expects.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array

IMAGENET_MEAN = (0.485, 0.456, 0.406)  # per-channel RGB mean of ImageNet, in [0, 1]
IMAGENET_STD = (0.229, 0.224, 0.225)  # per-channel RGB standard deviation of ImageNet


def to_unit(x: Array) -> Array:
  """uint8 in [0, 255] or float in [0, 1] -> float32 in [0, 1], any shape."""
  if x.dtype == jnp.uint8:
    return x.astype(jnp.float32) / 255.0
  return x.astype(jnp.float32)


def normalise(rgb01: Array) -> Array:
  """[..., 3] float RGB in [0, 1] -> (rgb01 - IMAGENET_MEAN) / IMAGENET_STD per channel."""
  return (rgb01 - jnp.asarray(IMAGENET_MEAN)) / jnp.asarray(IMAGENET_STD)
