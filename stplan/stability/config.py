"""The surrogate network's architecture as a typed, frozen config (kept free of torch).

The artefact loader reads it from ``model.json`` and checks it without importing torch;
:class:`stplan.stability.model.LTRTransformer` builds the network from it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["ModelConfig"]


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of :class:`LTRTransformer`."""

    n_features: int = 6  # tokens: mu, speed, payload_kg, kappa_rel, w1, w2
    d_model: int = 32  # token width
    n_heads: int = 4  # attention heads per layer
    n_encoder_layers: int = 4  # paper: four identical encoders
    n_decoder_layers: int = 1  # paper: "the decoder" (one)
    dim_feedforward: int = 64  # hidden width of the ReLU FFN (eq 24)
    dropout: float = 0.0
    norm_first: bool = False  # post-norm = vanilla Transformer

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> "ModelConfig":
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown architecture keys {sorted(unknown)}")
        return cls(**d)
