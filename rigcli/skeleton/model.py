"""The skeleton generator: a point-cloud shape encoder whose tokens prefix a decoder-only transformer.

Shape encoder (as Michelangelo / 3DShape2VecSet): Fourier-embedded points with normals, read by
learned latent queries through cross-attention, refined by self-attention. Decoder (OPT-like):
learned positions, pre-LayerNorm blocks, causal scaled-dot-product attention, a KV cache for
generation. The sequence is [shape tokens] <bos> bone tokens... <eos>.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from rigcli.layers import Block, ShapeEncoder, fourier_features, fourier_frequencies
from rigcli.skeleton.tokens import BINS, BOS, EOS, PAD, TOKENS_PER_BONE, VOCAB_SIZE


@dataclass
class SkeletonModelConfig:
    width: int = 256
    heads: int = 8
    shape_tokens: int = 64
    encoder_layers: int = 2
    decoder_layers: int = 6
    fourier_frequencies: int = 8
    max_bones: int = 100
    points: int = 4096  # surface points the encoder reads, in training and at inference
    # Grounding (off in the first shipped models): shape tokens anchored at surface points, and
    # each bin token's embedding told its coordinate, so neighbouring bins start out alike.
    grounded: bool = False

    @property
    def max_sequence(self) -> int:
        """Shape tokens, <bos>, 6 tokens per bone and <eos>."""
        return self.shape_tokens + 2 + TOKENS_PER_BONE * self.max_bones

    def to_dict(self) -> dict:
        return asdict(self)


class SkeletonTransformer(nn.Module):
    """Next-token model over skeleton tokens conditioned on a prefix of shape tokens."""

    def __init__(self, config: SkeletonModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = ShapeEncoder(config.width, config.heads, config.shape_tokens, config.encoder_layers,
                                    config.fourier_frequencies, point_queries=config.grounded)
        self.token_embedding = nn.Embedding(VOCAB_SIZE, config.width)
        if config.grounded:
            self.register_buffer("frequencies", fourier_frequencies(config.fourier_frequencies))
            self.coordinate = nn.Linear(2 * config.fourier_frequencies, config.width, bias=False)
            nn.init.zeros_(self.coordinate.weight)  # as the encoder's anchors: fine-tuning starts where it was
        self.position_embedding = nn.Embedding(config.max_sequence, config.width)
        self.blocks = nn.ModuleList(Block(config.width, config.heads) for _ in range(config.decoder_layers))
        self.norm = nn.LayerNorm(config.width)
        self.head = nn.Linear(config.width, VOCAB_SIZE, bias=False)

    def embed(self, tokens: torch.Tensor) -> torch.Tensor:
        """`(B,T)` tokens -> `(B,T,width)`; bins also by the Fourier features of their centres."""
        x = self.token_embedding(tokens)
        if not self.config.grounded:
            return x
        is_bin = tokens < BINS
        centres = (tokens.clamp(max=BINS - 1).to(x.dtype) + 0.5) / BINS - 0.5
        return x + self.coordinate(fourier_features(centres[..., None], self.frequencies)) * is_bin[..., None]

    def decode(self, x: torch.Tensor, start: int, caches: list[dict] | None = None) -> torch.Tensor:
        """Logits for embedded inputs `x` placed at sequence positions `start...`."""
        positions = torch.arange(start, start + x.shape[1], device=x.device)
        x = x + self.position_embedding(positions)
        for i, block in enumerate(self.blocks):
            x = block(x, causal=True, cache=None if caches is None else caches[i])
        return self.head(self.norm(x))

    def forward(self, points: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """Mean cross-entropy of `tokens` (`(B,T)`, starting with <bos>, padded with <pad>)."""
        shape = self.encoder(points)
        logits = self.decode(torch.cat([shape, self.embed(tokens)], dim=1), 0)
        # The output at <bos> and each bone token predicts the token after it.
        predicted = logits[:, shape.shape[1] : -1]
        return F.cross_entropy(predicted.reshape(-1, VOCAB_SIZE), tokens[:, 1:].reshape(-1), ignore_index=PAD)

    @torch.no_grad()
    def generate(
        self,
        points: torch.Tensor,
        temperature: float = 0.0,
        top_k: int = 0,
        top_p: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> list[int]:
        """Bone tokens for one point cloud `(N,6)`: greedy when `temperature` is 0, else sampled.

        Only well-formed sequences can come out: <eos> is allowed only between bones, and the
        sequence stops at <eos> or after `max_bones` bones.
        """
        caches = [{} for _ in self.blocks]
        shape = self.encoder(points[None])
        start = self.embed(torch.tensor([[BOS]], device=points.device))
        logits = self.decode(torch.cat([shape, start], dim=1), 0, caches)[0, -1]
        tokens: list[int] = []
        position = shape.shape[1] + 1
        while len(tokens) < TOKENS_PER_BONE * self.config.max_bones:
            allowed = torch.zeros(VOCAB_SIZE, dtype=torch.bool, device=logits.device)
            allowed[:BINS] = True
            allowed[EOS] = len(tokens) % TOKENS_PER_BONE == 0 and len(tokens) > 0
            token = pick(logits.masked_fill(~allowed, -math.inf), temperature, top_k, top_p, generator)
            if token == EOS:
                break
            tokens.append(token)
            step = self.embed(torch.tensor([[token]], device=points.device))
            logits = self.decode(step, position, caches)[0, -1]
            position += 1
        return tokens


def pick(logits: torch.Tensor, temperature: float, top_k: int, top_p: float,
         generator: torch.Generator | None) -> int:
    """The next token: argmax, or a sample from the temperature-scaled top-k / nucleus."""
    if temperature <= 0:
        return int(logits.argmax())
    logits = logits / temperature
    if top_k > 0:
        threshold = torch.topk(logits, min(top_k, logits.numel())).values[-1]
        logits = logits.masked_fill(logits < threshold, -math.inf)
    if top_p < 1.0:
        ordered, index = torch.sort(logits, descending=True)
        cumulative = torch.softmax(ordered, dim=-1).cumsum(dim=-1)
        # Keep the smallest set whose probability reaches top_p (the first token always stays).
        drop = cumulative - torch.softmax(ordered, dim=-1) >= top_p
        logits = logits.masked_fill(torch.zeros_like(drop).scatter(0, index, drop), -math.inf)
    return int(torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=generator))
