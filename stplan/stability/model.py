"""The Transformer surrogate of the roll boundary (paper section 4.1, fig 7), built from ``torch.nn`` layers.

Two questions, two answers (docs/stability.md#two-questions): the network predicts LTR_max
for runs the truck survives (regression, the paper's output) and the log-odds that the run
fails (the truck leaves its path, lifts a wheel or rolls over: classification).

Data flow for one sample x = (mu, v, payload, kappa_rel, w1, w2), already min-max scaled (eq 18;
kappa_rel is the road curvature signed relative to the change, :mod:`stplan.stability.features`):

1. Feature tokens: feature j becomes the token t_j = x_j * W_j + b_j in R^d_model
   (a per-feature linear embedding, as FT-Transformer's tokenizer). The paper feeds
   the raw row to the encoder; a scalar cannot carry d_model channels, so some
   embedding is implied and this is the standard one for numeric tabular features.
2. Sinusoidal positional encoding over the six feature tokens (eq 19), pos = j.
3. Encoder: ``nn.TransformerEncoder`` of four identical layers, each multi-head
   self-attention (eq 20-23) and a ReLU feed-forward network (eq 24).
4. Decoder: ``nn.TransformerDecoder`` (masked multi-head self-attention,
   encoder-decoder attention, ReLU FFN). Reading: the output sequence is the two
   answers, so the decoder input is two learned query tokens (plus the position-0 and
   position-1 encodings): token 0 answers "LTR_max", token 1 "failure". The causal mask
   of the paper lets the failure token read the LTR token, not the reverse, so the
   regression does not depend on the classifier. The encoder-decoder attention is what
   does the work: each query reads the six encoded feature tokens.
5. Linear heads: the paper's linear regression head on token 0 -> the standardised
   LTR_max; a linear classification head on token 1 -> the failure logit.
   ``forward`` returns ``(batch, 2)``: column 0 the standardised LTR_max, column 1 the logit.

Post-norm layers (``norm_first=False``) are the vanilla Transformer of the paper's
fig 7; ``norm_first=True`` (pre-norm, as FT-Transformer) is available in the config.
Dropout defaults to 0: the target is a deterministic function of the features, and
dropout only adds noise to a 1 000-sample fit.
"""
from __future__ import annotations

import math
import torch
from torch import nn

from stplan.stability.config import ModelConfig

__all__ = ["ModelConfig", "LTRTransformer", "sinusoidal_encoding"]


def sinusoidal_encoding(n_pos: int, d_model: int) -> torch.Tensor:
    """Eq 19: PE(pos, 2i) = sin(pos / 10000^(2i/d)), PE(pos, 2i+1) = cos(same), shape (n_pos, d_model)."""
    pos = torch.arange(n_pos, dtype=torch.float64)[:, None]
    two_i = torch.arange(0, d_model, 2, dtype=torch.float64)
    angle = pos / torch.pow(10000.0, two_i / d_model)
    pe = torch.zeros(n_pos, d_model, dtype=torch.float64)
    pe[:, 0::2] = torch.sin(angle)
    pe[:, 1::2] = torch.cos(angle[:, : d_model // 2])
    return pe.to(torch.float32)


class LTRTransformer(nn.Module):
    """Encoder-decoder Transformer: (batch, 6) scaled features -> (batch, 2) = (standardised LTR_max, failure logit)."""

    def __init__(self, config: ModelConfig = ModelConfig()):
        super().__init__()
        c = config
        if c.d_model % c.n_heads or c.d_model % 2:
            raise ValueError("d_model must be even and divisible by n_heads")
        self.config = c
        # per-feature linear embedding (token_j = x_j W_j + b_j)
        self.token_weight = nn.Parameter(torch.empty(c.n_features, c.d_model))
        self.token_bias = nn.Parameter(torch.empty(c.n_features, c.d_model))
        bound = 1.0 / math.sqrt(c.d_model)
        nn.init.uniform_(self.token_weight, -bound, bound)
        nn.init.uniform_(self.token_bias, -bound, bound)
        self.register_buffer("pos_encoding", sinusoidal_encoding(c.n_features, c.d_model), persistent=False)
        enc_layer = nn.TransformerEncoderLayer(c.d_model, c.n_heads, c.dim_feedforward, c.dropout,
                                               activation="relu", batch_first=True, norm_first=c.norm_first)
        # nested tensors only pay off for padded sequences; off also silences the norm_first warning
        self.encoder = nn.TransformerEncoder(enc_layer, c.n_encoder_layers, enable_nested_tensor=False)
        dec_layer = nn.TransformerDecoderLayer(c.d_model, c.n_heads, c.dim_feedforward, c.dropout,
                                               activation="relu", batch_first=True, norm_first=c.norm_first)
        self.decoder = nn.TransformerDecoder(dec_layer, c.n_decoder_layers)
        self.query = nn.Parameter(torch.zeros(1, 2, c.d_model))  # (LTR_max, failure)
        nn.init.normal_(self.query, std=0.02)
        self.register_buffer("query_mask", nn.Transformer.generate_square_subsequent_mask(2), persistent=False)
        self.final_norm = nn.LayerNorm(c.d_model) if c.norm_first else nn.Identity()
        self.head = nn.Linear(c.d_model, 1)  # regression head (the paper's)
        self.failure_head = nn.Linear(c.d_model, 1)  # classification head

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 2 or x.shape[1] != self.config.n_features:
            raise ValueError(f"expected (batch, {self.config.n_features}) features, got {tuple(x.shape)}")
        tokens = x[:, :, None] * self.token_weight + self.token_bias + self.pos_encoding
        memory = self.encoder(tokens)
        tgt = (self.query + self.pos_encoding[:2]).expand(x.shape[0], 2, -1)
        out = self.final_norm(self.decoder(tgt, memory, tgt_mask=self.query_mask, tgt_is_causal=True))
        return torch.cat([self.head(out[:, 0]), self.failure_head(out[:, 1])], dim=1)
