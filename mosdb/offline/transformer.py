"""The decision-transformer block shared by CDT (baselines/) and MOSDT (mosdt/), and a cheap dropout.

The block mirrors OSRL's ``TransformerBlock`` in structure, parameter names and count (weights in an
``nn.MultiheadAttention``), and computes the same function faster: a packed projection, fused causal
attention at inference, a cheap dropout mask in training. ``attn_mask`` and ``cache`` serve
incremental decoding (MOSDT's execution keeps a rolling key/value cache per block).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F


def keep_mask(like: torch.Tensor, p: float) -> torch.Tensor:
    """A 0/1 tensor shaped and typed like ``like``: 1 where dropout keeps (probability ``1 - p`` up
    to 2**-32, or 2**-16 for a bfloat16 or float16 ``like``, which draws half the random bits), else 0.

    ``F.dropout`` draws its mask with ``bernoulli_``, which on CPU costs about twice as much as
    drawing raw 64-bit words; the OSRL CDT step spends a quarter of its time there. Each element is
    kept iff a uniform int32 (half a random 64-bit word of torch's generator) is at or above a
    threshold; the comparison writes the float mask directly, so ``x * mask`` (forward) and
    ``grad * mask`` (backward) need no dtype conversion (a bool mask costs one per use).
    """
    n = like.numel()
    # 16-bit draws for 16-bit floats: p exact to 2**-16, below their own rounding.
    bits, draw = (16, torch.int16) if like.dtype in (torch.bfloat16, torch.float16) else (32, torch.int32)
    per_word = 64 // bits
    words = torch.empty((n + per_word - 1) // per_word, dtype=torch.int64, device=like.device).random_(-(2**63), None)
    keep = torch.empty(like.shape, dtype=like.dtype, device=like.device)
    threshold = int(round(p * 2.0**bits)) - 2 ** (bits - 1)
    return torch.ge(words.view(draw)[:n].view(like.shape), threshold, out=keep)


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Inverted dropout, the same distribution as ``F.dropout`` with a cheaper mask (:func:`keep_mask`).

    Where the input comes from a linear map or LayerNorm, folding the 1 / (1 - p) into its weights
    and applying ``x * keep_mask(x, p)`` saves a pass (the block does that).
    """
    if not training or p == 0.0:
        return x
    return x * keep_mask(x, p) * (1.0 / (1.0 - p))


class TransformerBlock(nn.Module):
    """Pre-LN causal transformer block of OSRL's (and CORL's) decision transformers.

    x + drop(attn(LN(x))), then x + drop(mlp(LN(x))), MLP 4x with GELU; attention dropout on the
    attention weights. Weights live in an ``nn.MultiheadAttention`` (same names and count as OSRL);
    ``forward`` computes the same function faster. Left-aligned sequences (padding only at the end)
    need no padding mask: under the causal mask no real token ever attends to a padded one.
    """

    def __init__(self, embedding_dim: int, num_heads: int, attention_dropout: float, residual_dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(embedding_dim)
        self.norm2 = nn.LayerNorm(embedding_dim)
        self.attention = nn.MultiheadAttention(embedding_dim, num_heads, attention_dropout, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(embedding_dim, 4 * embedding_dim), nn.GELU(),
                                 nn.Linear(4 * embedding_dim, embedding_dim), nn.Dropout(residual_dropout))
        self.num_heads = num_heads
        self.attention_dropout, self.residual_dropout = attention_dropout, residual_dropout

    def attend(self, x: torch.Tensor, attn_mask: torch.Tensor | None = None,
               cache: tuple[torch.Tensor, torch.Tensor, slice] | None = None,
               queries: slice | torch.Tensor | None = None, out_scale: float = 1.0) -> torch.Tensor:
        """Multi-head self-attention of x (B, T, E) with the block's packed projections.

        Causal unless ``attn_mask`` (B or 1, 1, T, S) bool says where each query may attend (True).
        ``cache``: (keys, values, where), ring buffers (B, H, S, E/H) of earlier tokens; this call's
        keys and values are written at ``where`` (a slice of S) and the queries attend over the ring.
        ``queries``: only these positions (a slice or index tensor of T) attend, causally; the output
        is (B, T', E). ``out_scale`` multiplies the output (folded into the projection).
        """
        B, T, E = x.shape
        H, d = self.num_heads, E // self.num_heads
        w, b = self.attention.in_proj_weight, self.attention.in_proj_bias
        by_hand = self.training and self.attention_dropout > 0 and cache is None
        if by_hand:  # fold the softmax scale into the query projection (saves a pass over q)
            scale = 1.0 / math.sqrt(d)
            w, b = torch.cat([w[:E] * scale, w[E:]]), torch.cat([b[:E] * scale, b[E:]])
        if queries is not None:  # keys and values of every token, queries of the chosen ones
            kv = F.linear(x, w[E:], b[E:]).view(B, T, 2, H, d).permute(2, 0, 3, 1, 4)
            q = F.linear(x[:, queries], w[:E], b[:E]).view(B, -1, H, d).transpose(1, 2)
            k, v = kv.contiguous().unbind(0) if by_hand else kv.unbind(0)
            position = torch.arange(T, device=x.device)
            attn_mask = position[None, :] <= position[queries, None]
            return self._attend(q.contiguous() if by_hand else q, k, v, attn_mask, out_scale)
        qkv = F.linear(x, w, b).view(B, T, 3, H, d).permute(2, 0, 3, 1, 4)  # (3, B, H, T, d)
        # By hand, one copy into head-major order serves the three matmuls (each would copy its own).
        q, k, v = (qkv.contiguous() if by_hand else qkv).unbind(0)
        if cache is not None:
            keys, values, where = cache
            keys[:, :, where], values[:, :, where] = k, v
            k, v = keys, values
        return self._attend(q, k, v, attn_mask, out_scale)

    def _attend(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, attn_mask: torch.Tensor | None,
                out_scale: float = 1.0) -> torch.Tensor:
        """q (B, H, T, d), k and v (B, H, S, d) -> out_proj of the attention times ``out_scale``, (B, T, E).
        In training with attention dropout, q arrives already multiplied by 1 / sqrt(d)."""
        B, H, T, d = q.shape
        w, b = self.attention.out_proj.weight, self.attention.out_proj.bias
        if self.training and self.attention_dropout > 0:
            # Fused SDPA kernels on CPU have no dropout (it falls back to a slow path): do it by hand,
            # with dropout's 1 / (1 - p) folded into the output projection.
            # The mask enters as an additive -inf bias inside the matmul (baddbmm); the softmax's
            # gradient is already 0 where its output is, so the backward needs no masking pass.
            S = k.shape[2]
            allowed = torch.ones(T, S, dtype=torch.bool, device=q.device).tril_() if attn_mask is None else attn_mask
            bias = torch.zeros(allowed.shape, dtype=q.dtype, device=q.device).masked_fill_(~allowed, float("-inf"))
            scores = torch.baddbmm(bias.expand(B * H, T, S) if bias.dim() == 2 else bias.expand(B, H, T, S)
                                   .reshape(B * H, T, S), q.reshape(B * H, T, d), k.reshape(B * H, S, d).transpose(1, 2))
            # In float32 whatever the scores' dtype: a no-op in fp32, and under CPU bf16 autocast the
            # bf16 softmax kernel and its backward cost 3-5x the float32 ones (MOSDT step: 10% of it).
            # Back in v's dtype (bf16 under autocast): the mask, its product and the matmul's input
            # are then half the bytes, and the matmul casts nothing.
            weights = torch.softmax(scores.view(B, H, T, S), dim=-1, dtype=torch.float32).to(v.dtype)
            out = torch.matmul(weights * keep_mask(weights, self.attention_dropout), v)
            w = w * (out_scale / (1.0 - self.attention_dropout))
        else:
            out = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask, is_causal=attn_mask is None)
            w = w * out_scale if out_scale != 1.0 else w
        b = b * out_scale if out_scale != 1.0 else b
        return F.linear(out.transpose(1, 2).reshape(B, T, H * d), w, b)

    def forward(self, x: torch.Tensor, attn_mask: torch.Tensor | None = None,
                cache: tuple[torch.Tensor, torch.Tensor, slice] | None = None,
                queries: slice | torch.Tensor | None = None) -> torch.Tensor:
        """x (B, T, E) -> (B, T, E), or (B, T', E) for the ``queries`` positions only (a last block
        whose other outputs nobody reads); ``attn_mask``, ``cache`` and ``queries`` as in :meth:`attend`.

        Residual dropout: 1 / (1 - p) is folded into the output projection and the second MLP layer,
        then the output is multiplied by the keep mask (same function as ``x + F.dropout(f(x))``, a pass less).
        """
        p = self.residual_dropout if self.training else 0.0
        scale = 1.0 / (1.0 - p)
        residual = x if queries is None else x[:, queries]
        a = self.attend(self.norm1(x), attn_mask, cache, queries, out_scale=scale)
        x = residual + (a * keep_mask(a, p) if p else a)
        fc1, gelu, fc2 = self.mlp[0], self.mlp[1], self.mlp[2]
        h = gelu(fc1(self.norm2(x)))
        m = F.linear(h, fc2.weight * scale, fc2.bias * scale) if p else fc2(h)
        return x + (m * keep_mask(m, p) if p else m)

    def reference_forward(self, x: torch.Tensor, padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        """OSRL's computation verbatim in torch terms (``nn.MultiheadAttention`` with both masks,
        ``nn.Dropout``): kept to check :meth:`forward` against and as the perf baseline."""
        T = x.shape[1]
        causal = ~torch.tril(torch.ones(T, T, device=x.device)).to(bool)
        h = self.norm1(x)
        attn = self.attention(h, h, h, attn_mask=causal, key_padding_mask=padding_mask, need_weights=False)[0]
        x = x + F.dropout(attn, self.residual_dropout, self.training)
        return x + self.mlp(self.norm2(x))


def init_gpt_weights(module: nn.Module) -> None:
    """OSRL's CDT initialisation (GPT-2's), for ``model.apply``: Linear and Embedding weights N(0, 0.02),
    zero biases, LayerNorm (1, 0). CDT and MOSDT share it (the paper: MOSDT follows CDT's network)."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.zeros_(module.bias)
        nn.init.ones_(module.weight)
