"""The skeleton generator: a point-cloud shape encoder whose tokens prefix a decoder-only transformer.

Shape encoder (as Michelangelo / 3DShape2VecSet): Fourier-embedded points with normals, read by
learned latent queries through cross-attention, refined by self-attention. Decoder (OPT-like):
learned positions, pre-LayerNorm blocks, causal scaled-dot-product attention, a KV cache for
generation. The sequence is [shape tokens] <bos> bone tokens... <eos>.

A guided model (`prior_bones` > 0) also reads the curve skeleton's bones (prior.py): each becomes a
query of the shape encoder beside the learned ones, its encoded token goes before the sequence
without a position (the prior's bones are a set), and a copy head can point at the bones' ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from rigcli.layers import Block, KVCache, ShapeEncoder, fourier_features, fourier_frequencies
from rigcli.models import ModelConfig
from rigcli.skeleton.tokens import BINS, BOS, EOS, PAD, TOKENS_PER_BONE, VOCAB_SIZE


@dataclass
class SkeletonModelConfig(ModelConfig):
    """The skeleton transformer's sizes, and the optional grounding and guidance."""

    width: int = 256
    heads: int = 8
    shape_tokens: int = 64
    encoder_layers: int = 2
    decoder_layers: int = 6
    fourier_frequencies: int = 8
    max_bones: int = 100
    # Grounding (off in the first shipped models): shape tokens anchored at surface points, and
    # each bin token's embedding told its coordinate, so neighbouring bins start out alike.
    grounded: bool = False
    # Guidance (off unless set): the number of curve-skeleton bones the model reads beside the points.
    prior_bones: int = 0

    @property
    def max_sequence(self) -> int:
        """Shape tokens, <bos>, 6 tokens per bone and <eos>."""
        return self.shape_tokens + 2 + TOKENS_PER_BONE * self.max_bones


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
        if config.prior_bones:
            self.prior = nn.Linear(2 * (3 + 6 * config.fourier_frequencies), config.width)
            self.copy = CopyHead(config.width, config.fourier_frequencies)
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

    def condition(self, points: torch.Tensor, prior: torch.Tensor | None = None) -> tuple[torch.Tensor, Prior | None]:
        """Shape tokens `(B,S,width)` of `points` `(B,N,6)` and, for a guided model, the encoded
        `prior` bones `(B,prior_bones,6)` (parent, then child joint)."""
        if not self.config.prior_bones:
            return self.encoder(points), None
        frequencies = self.encoder.frequencies
        bones = self.prior(torch.cat([prior, fourier_features(prior[..., :3], frequencies),
                                      fourier_features(prior[..., 3:], frequencies)], dim=-1))
        latents = self.encoder(points, extra=bones)
        bones = latents[:, self.config.shape_tokens :]
        return latents[:, : self.config.shape_tokens], Prior(bones, *self.copy.sources(bones, prior, frequencies))

    def decode(self, x: torch.Tensor, start: int, caches: list[KVCache] | None = None,
               unplaced: torch.Tensor | None = None) -> torch.Tensor:
        """Final hidden states for embedded inputs `x` placed at sequence positions `start...`,
        after the `unplaced` tokens (the prior's bones, which have no position), whose states come first."""
        positions = torch.arange(start, start + x.shape[1], device=x.device)
        x = x + self.position_embedding(positions)
        if unplaced is not None:
            x = torch.cat([unplaced, x], dim=1)
        for i, block in enumerate(self.blocks):
            x = block(x, causal=True, cache=None if caches is None else caches[i])
        return self.norm(x)

    def log_probs(self, hidden: torch.Tensor, first: int, prior: Prior | None, inputs: torch.Tensor,
                  copy_boost: float = 0.0) -> torch.Tensor:
        """`(B,T,VOCAB)` log-probabilities of the next tokens from `hidden` `(B,T,width)`, whose
        first state predicts bone token number `first`; a guided model mixes in its copy head,
        which reads the input tokens `inputs` (<bos> first), its gate's logit raised by `copy_boost`."""
        log_probs = F.log_softmax(self.head(hidden).float(), dim=-1)
        if prior is None:
            return log_probs
        return self.copy(hidden, log_probs, first, prior, inputs, copy_boost)

    def forward(self, points: torch.Tensor, tokens: torch.Tensor, prior: torch.Tensor | None = None) -> torch.Tensor:
        """Mean cross-entropy of `tokens` (`(B,T)`, starting with <bos>, padded with <pad>)."""
        shape, encoded = self.condition(points, prior)
        hidden = self.decode(torch.cat([shape, self.embed(tokens)], dim=1), 0,
                             unplaced=None if encoded is None else encoded.bones)
        # The state at <bos> and at each bone token predicts the token after it.
        log_probs = self.log_probs(hidden[:, hidden.shape[1] - tokens.shape[1] : -1], 0, encoded, tokens)
        return F.nll_loss(log_probs.reshape(-1, VOCAB_SIZE), tokens[:, 1:].reshape(-1), ignore_index=PAD)

    @torch.no_grad()
    def generate(
        self,
        points: torch.Tensor,
        prior: torch.Tensor | None = None,
        count: int = 1,
        temperature: float = 0.0,
        top_p: float = 1.0,
        generator: torch.Generator | None = None,
        copy_boost: float = 0.0,
    ) -> list[list[int]]:
        """`count` bone-token sequences for one point cloud `(N,6)` (and a guided model's
        `(prior_bones,6)` prior), decoded side by side: greedy when `temperature` is 0, else sampled.
        `copy_boost` is added to a guided model's copy-gate logit, to copy from the prior more than
        it learned to.

        Only well-formed sequences can come out: <eos> is allowed only between bones, and a
        sequence stops at <eos> or after `max_bones` bones.
        """
        caches = [KVCache(self.config.prior_bones + self.config.max_sequence) for _ in self.blocks]
        shape, encoded = self.condition(points[None], None if prior is None else prior[None])
        shape = shape.expand(count, -1, -1)
        if encoded is not None:
            encoded = Prior(*(t.expand(count, *t.shape[1:]) for t in (encoded.bones, encoded.keys, encoded.bins)))
        inputs = torch.full((count, 1), BOS, device=points.device)
        hidden = self.decode(torch.cat([shape, self.embed(inputs)], dim=1), 0, caches,
                             None if encoded is None else encoded.bones)
        sequences: list[list[int]] = [[] for _ in range(count)]
        rows = torch.arange(count, device=points.device)  # the draws still being decoded
        within_bone = torch.arange(VOCAB_SIZE, device=points.device) >= BINS  # masked: only bins
        between_bones = within_bone.clone()
        between_bones[EOS] = False
        for step in range(TOKENS_PER_BONE * self.config.max_bones):
            log_probs = self.log_probs(hidden[:, -1:], step, encoded, inputs, copy_boost)[:, -1]
            masked = between_bones if step % TOKENS_PER_BONE == 0 and step > 0 else within_bone
            tokens = pick(log_probs.masked_fill(masked, -math.inf), temperature, top_p, generator)
            ended = tokens == EOS
            if ended.any():  # drop the ended rows: the batch waits on its longest draw, often alone
                for row, sequence in zip(rows[ended].tolist(), inputs[ended]):
                    sequences[row] = sequence[1:].tolist()
                if ended.all():
                    return sequences
                going = torch.nonzero(~ended)[:, 0]
                rows, inputs, tokens = rows[going], inputs[going], tokens[going]
                if encoded is not None:
                    encoded = Prior(encoded.bones[going], encoded.keys[going], encoded.bins[going])
                for cache in caches:
                    cache.keep(going)
            inputs = torch.cat([inputs, tokens[:, None]], dim=1)
            hidden = self.decode(self.embed(tokens[:, None]), shape.shape[1] + 1 + step, caches)
        for row, sequence in zip(rows.tolist(), inputs):  # these reached the bone cap
            sequences[row] = sequence[1:].tolist()
        return sequences


@dataclass
class Prior:
    """A guided model's encoded prior: bone tokens `(B,K,width)` for the decoder, and for the copy
    head each bone end's key `(B,2K,width)` and coordinate bins `(B,2K,3)`."""

    bones: torch.Tensor
    keys: torch.Tensor
    bins: torch.Tensor


class CopyHead(nn.Module):
    """A pointer to the prior's bone ends (as pointer-generator networks copy words): each step
    attends over the ends, and the attention, spread over a few bins around each end's coordinate
    on the axis being predicted, is mixed with the decoder's own distribution by a learned gate.

    The decoder alone learns only slowly to carry a coordinate from a prior token to the output; the
    pointer makes "this joint sits near that curve-skeleton joint" one attention away. Once a
    joint's x (or x and y) is written, the attention is told how far each end lies from it, so the
    learned part only has to pick the end for a joint's first coordinate.
    """

    def __init__(self, width: int, frequencies: int, spread: int = 2, tolerance: int = 4) -> None:
        """`spread`: the standard deviation, in bins, of the bump put around each end's coordinate;
        `tolerance`: that of the Gaussian match between an end and the joint's coordinates written so far."""
        super().__init__()
        self.tolerance = tolerance
        self.query = nn.Linear(width, width)
        self.key = nn.Linear(width + 6 * frequencies, width)
        self.gate = nn.Linear(width, 1)
        nn.init.zeros_(self.gate.weight)
        nn.init.constant_(self.gate.bias, -2.0)  # copy little at first: a fine-tune starts near its init
        offsets = torch.arange(-3 * spread, 3 * spread + 1, dtype=torch.float32)
        kernel = torch.exp(-0.5 * (offsets / spread) ** 2)
        self.register_buffer("kernel", (kernel / kernel.sum())[None, None], persistent=False)

    def sources(self, bones: torch.Tensor, prior: torch.Tensor, frequencies: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys `(B,2K,width)` and coordinate bins `(B,2K,3)` of the `prior` `(B,K,6)` bones' ends."""
        ends = torch.cat([prior[..., :3], prior[..., 3:]], dim=1)
        keys = self.key(torch.cat([bones.repeat(1, 2, 1), fourier_features(ends, frequencies)], dim=-1))
        return keys, ((ends + 0.5) * BINS).floor().clamp(0, BINS - 1).long()

    def forward(self, hidden: torch.Tensor, log_probs: torch.Tensor, first: int, prior: Prior,
                inputs: torch.Tensor, boost: float = 0.0) -> torch.Tensor:
        """`log_probs` `(B,T,VOCAB)` mixed with the copy distribution; step t predicts bone token
        `first + t`, whose axis is its index modulo 3. `inputs` are the decoder's input tokens,
        <bos> first, so bone token i is `inputs[:, i + 1]`. `boost` raises the gate's logit."""
        steps = torch.arange(first, first + hidden.shape[1], device=hidden.device)
        axes = steps % 3
        match = self.query(hidden) @ prior.keys.transpose(1, 2) / math.sqrt(hidden.shape[-1])
        for axis in range(2):  # the joint's coordinates already written on the axes before this step's
            written = axes > axis
            index = torch.where(written, steps - axes + axis + 1, 0).expand(len(inputs), -1)
            offset = inputs.gather(1, index)[..., None] - prior.bins[:, None, :, axis]  # (B,T,2K), in bins
            match = match - written[:, None] * 0.5 * (offset / self.tolerance) ** 2
        attention = torch.softmax(match, dim=-1)
        bins = prior.bins.permute(0, 2, 1)[:, axes]  # (B,T,2K): each end's bin on each step's axis
        copied = torch.zeros(*hidden.shape[:2], BINS, device=hidden.device).scatter_add_(2, bins, attention.float())
        copied = F.conv1d(copied.reshape(-1, 1, BINS), self.kernel, padding=self.kernel.shape[-1] // 2)
        gate = torch.sigmoid(self.gate(hidden).float() + boost)
        generated = log_probs + torch.log1p(-gate)  # the decoder's share of every token
        mixed_bins = torch.logaddexp(generated[..., :BINS],
                                     copied.reshape(*hidden.shape[:2], BINS).clamp_min(1e-12).log() + gate.log())
        return torch.cat([mixed_bins, generated[..., BINS:]], dim=-1)


def pick(logits: torch.Tensor, temperature: float, top_p: float, generator: torch.Generator | None) -> torch.Tensor:
    """The next token of each row of `logits` `(R,VOCAB)`: argmax, or a sample from the
    temperature-scaled nucleus."""
    if temperature <= 0:
        return logits.argmax(dim=-1)
    logits = logits / temperature
    if top_p < 1.0:
        ordered, index = torch.sort(logits, descending=True, dim=-1)
        probabilities = torch.softmax(ordered, dim=-1)
        # Keep the smallest set whose probability reaches top_p (the first token always stays).
        drop = probabilities.cumsum(dim=-1) - probabilities >= top_p
        logits = logits.masked_fill(torch.zeros_like(drop).scatter(-1, index, drop), -math.inf)
    return torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=generator)[:, 0]
