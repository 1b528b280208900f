"""Transformer noise-prediction network with a cacheable observation memory.

The observation tokens go through an encoder once per prediction; its output (the memory) and every decoder
layer's cross-attention keys/values depend only on the observation, not on the diffusion step, so the fast
path computes them once and reuses them for all denoising steps. The diffusion step enters through an
embedding added to the action tokens (diffusion_policy puts it in the memory, which would defeat the cache).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

KV = tuple[torch.Tensor, torch.Tensor]


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of integer diffusion steps (B,) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)


class DecoderLayer(nn.Module):
    """Pre-norm self-attention, cross-attention to the memory, feed-forward."""

    def __init__(self, n_emb: int, n_heads: int, ffn_mult: int, dropout: float) -> None:
        super().__init__()
        self.n_heads, self.dropout = n_heads, dropout
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(n_emb), nn.LayerNorm(n_emb), nn.LayerNorm(n_emb)
        self.qkv = nn.Linear(n_emb, 3 * n_emb)
        self.self_out = nn.Linear(n_emb, n_emb)
        self.q = nn.Linear(n_emb, n_emb)
        self.kv = nn.Linear(n_emb, 2 * n_emb)
        self.cross_out = nn.Linear(n_emb, n_emb)
        self.ffn = nn.Sequential(nn.Linear(n_emb, ffn_mult * n_emb), nn.GELU(), nn.Dropout(dropout),
                                 nn.Linear(ffn_mult * n_emb, n_emb))
        self.drop = nn.Dropout(dropout)

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        return x.reshape(b, n, self.n_heads, d // self.n_heads).transpose(1, 2)

    def _merge(self, x: torch.Tensor) -> torch.Tensor:
        b, h, n, d = x.shape
        return x.transpose(1, 2).reshape(b, n, h * d)

    def memory_kv(self, memory: torch.Tensor) -> KV:
        k, v = self.kv(memory).chunk(2, dim=-1)
        return self._heads(k), self._heads(v)

    def forward(self, x: torch.Tensor, kv: KV) -> torch.Tensor:
        p = self.dropout if self.training else 0.0
        q, k, v = (self._heads(a) for a in self.qkv(self.norm1(x)).chunk(3, dim=-1))
        x = x + self.drop(self.self_out(self._merge(F.scaled_dot_product_attention(q, k, v, dropout_p=p))))
        q = self._heads(self.q(self.norm2(x)))
        x = x + self.drop(self.cross_out(self._merge(F.scaled_dot_product_attention(q, kv[0], kv[1], dropout_p=p))))
        return x + self.drop(self.ffn(self.norm3(x)))


class TransformerDenoiser(nn.Module):
    """eps_theta(noisy action chunk, diffusion step, observation tokens) -> (B, horizon, action_dim)."""

    def __init__(self, action_dim: int, horizon: int, n_cond_tokens: int, n_emb: int, n_heads: int,
                 n_cond_layers: int, n_layers: int, ffn_mult: int, dropout: float) -> None:
        super().__init__()
        self.n_emb = n_emb
        self.action_in = nn.Linear(action_dim, n_emb)
        self.action_pos = nn.Parameter(torch.zeros(1, horizon, n_emb))
        self.time_mlp = nn.Sequential(nn.Linear(n_emb, 4 * n_emb), nn.Mish(), nn.Linear(4 * n_emb, n_emb))
        self.cond_pos = nn.Parameter(torch.zeros(1, n_cond_tokens, n_emb))
        layer = nn.TransformerEncoderLayer(n_emb, n_heads, ffn_mult * n_emb, dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.cond_encoder = (nn.TransformerEncoder(layer, n_cond_layers, enable_nested_tensor=False)
                             if n_cond_layers else nn.Identity())
        self.cond_norm = nn.LayerNorm(n_emb)
        self.layers = nn.ModuleList(DecoderLayer(n_emb, n_heads, ffn_mult, dropout) for _ in range(n_layers))
        self.out_norm = nn.LayerNorm(n_emb)
        self.action_out = nn.Linear(n_emb, action_dim)
        nn.init.normal_(self.action_pos, std=0.02)
        nn.init.normal_(self.cond_pos, std=0.02)

    def memory(self, cond_tokens: torch.Tensor) -> list[KV]:
        """The cacheable part: (B, n_cond_tokens, n_emb) -> every decoder layer's cross-attention K, V."""
        memory = self.cond_norm(self.cond_encoder(cond_tokens + self.cond_pos))
        return [layer.memory_kv(memory) for layer in self.layers]

    def time_embedding(self, t: torch.Tensor) -> torch.Tensor:
        """(B,) diffusion steps -> (B, n_emb); observation-independent, so the fast path computes it once for
        all inference steps."""
        return self.time_mlp(timestep_embedding(t, self.n_emb))

    def denoise(self, noisy_action: torch.Tensor, t: torch.Tensor | None, kv: list[KV],
                time: torch.Tensor | None = None) -> torch.Tensor:
        """One noise prediction given the cached memory (and optionally the precomputed step embedding)."""
        if time is None:
            if t.ndim == 0:
                t = t.expand(noisy_action.shape[0])
            time = self.time_embedding(t)
        x = self.action_in(noisy_action) + self.action_pos + time[:, None, :]
        for layer, layer_kv in zip(self.layers, kv, strict=True):
            x = layer(x, layer_kv)
        return self.action_out(self.out_norm(x))

    def forward(self, noisy_action: torch.Tensor, t: torch.Tensor, cond_tokens: torch.Tensor) -> torch.Tensor:
        return self.denoise(noisy_action, t, self.memory(cond_tokens))
