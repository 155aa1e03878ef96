"""Dynamic interaction graph encoder after dNRI (Graber & Schwing 2020), with Bernoulli edges.

Per frame a GNN over the objects turns every ordered pair ``(sender j, receiver i)`` into an embedding (node MLP,
edge MLP on ``[h_j, h_i, g, g^2]`` with ``g = x_j - x_i``, mean over the senders into each receiver, edge MLP
again with a skip of the first edge embedding). ``g`` and ``g^2`` are our addition to dNRI: contacts are
decided by distances, which an MLP on ``[h_j, h_i]`` learns only slowly (trained on the true contacts of a
synthetic world with a linear head, F1 0.94 after 250 steps with ``g`` alone, 0.96 after 150 with ``g^2``). A GRU over the
past of each pair's embeddings gives the prior of the edge ``j -> i`` for the transition ``t -> t + 1``; a GRU
run backwards over the whole window, joined with the forward state, gives the posterior; both heads also see
the frame's pair embedding, so a contact at ``t`` need not pass through a GRU. Logits are not bounded: squashed
into (-3, 3) by a tanh, the same encoder never learned those contacts (F1 0.0 after 200 steps, 0.97 without),
since the negatives push the raw logits into the tanh's flat tails.

Pair tensors are indexed ``[..., sender, receiver]`` like ``DynamicInteractionGraph.edges``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from torch import nn

from worldmodel.nn.layers import mlp
from worldmodel.nn.masks import gumbel_sigmoid

EDGE_TAU = 0.5  # Gumbel-sigmoid temperature of the interaction edges (dNRI)
# edges start on, as the step-1 masks do: the predictors first learn to use the messages, then the posterior
# learns to switch off the edges whose message does not help (started off, no message ever got a gradient)
EDGE_INIT_LOGIT = 1.0  # not higher: the relaxed sample saturates at logit / EDGE_TAU and its gradient vanishes


def pair_mask(valid: torch.Tensor) -> torch.Tensor:
    """``valid`` (..., K) bool -> (..., K, K) bool: both slots hold an object and sender != receiver."""
    K = valid.shape[-1]
    eye = torch.eye(K, dtype=torch.bool, device=valid.device)
    return valid[..., :, None] & valid[..., None, :] & ~eye


def transition_pairs(valid: torch.Tensor) -> torch.Tensor:
    """``valid`` (B, T + 1, K) -> (B, T, K, K) bool: the pairs that can interact in each transition (both
    objects exist at ``t`` and ``t + 1``)."""
    return pair_mask(valid[:, :-1]) & pair_mask(valid[:, 1:])


def bernoulli_kl(posterior_logits: torch.Tensor, prior_logits: torch.Tensor) -> torch.Tensor:
    """Elementwise ``KL(Bern(sigmoid(q)) || Bern(sigmoid(p)))`` from logits, in nats."""
    q = torch.sigmoid(posterior_logits)
    log_q, log_not_q = F.logsigmoid(posterior_logits), F.logsigmoid(-posterior_logits)
    log_p, log_not_p = F.logsigmoid(prior_logits), F.logsigmoid(-prior_logits)
    return q * (log_q - log_p) + (1 - q) * (log_not_q - log_not_p)


def sample_edges(logits: torch.Tensor, mask: torch.Tensor, training: bool) -> torch.Tensor:
    """Edges from logits: a relaxed Bernoulli sample (temperature ``EDGE_TAU``) in training, ``logit > 0`` else;
    zero outside ``mask`` (same shape)."""
    edges = gumbel_sigmoid(logits, EDGE_TAU) if training else (logits > 0).to(logits.dtype)
    return edges * mask


@dataclass(frozen=True)
class EdgeEncoding:
    """Prior and posterior edge logits over a window of ``T`` transitions, and their KL."""

    prior_logits: torch.Tensor  # (B, T, K, K) [sample, step, sender, receiver]
    posterior_logits: torch.Tensor  # (B, T, K, K)
    mask: torch.Tensor  # (B, T, K, K) bool, pairs that can interact
    kl: torch.Tensor  # (B, T, K) KL of the edges into each receiver, summed over senders, nats

    def check_shapes(self, batch: int, steps: int, objects: int) -> None:
        """Raise AssertionError unless every field has the leading shape ``(batch, steps, objects)``."""
        pairs = (batch, steps, objects, objects)
        for name in ("prior_logits", "posterior_logits", "mask"):
            assert getattr(self, name).shape == pairs, (name, getattr(self, name).shape)
        assert self.kl.shape == pairs[:3], self.kl.shape


class PairEmbedding(nn.Module):
    """The dNRI per-frame GNN: objects (B, K, F) -> pair embeddings (B, K, K, H) [sender, receiver]."""

    def __init__(self, object_features: int, hidden: int) -> None:
        super().__init__()
        self.node = mlp(object_features, hidden, hidden, activation=nn.ELU, last_activation=True)
        self.edge = mlp(2 * hidden + 2 * object_features, hidden, hidden, activation=nn.ELU, last_activation=True)
        self.aggregate = mlp(hidden, hidden, hidden, activation=nn.ELU, last_activation=True)
        self.edge_out = mlp(3 * hidden, hidden, hidden, activation=nn.ELU, last_activation=True)

    def pairs(self, nodes: torch.Tensor) -> torch.Tensor:
        """(..., K, H) -> (..., K, K, 2H): ``[h_sender, h_receiver]`` for every ordered pair."""
        senders, receivers = self.ends(nodes)
        return torch.cat([senders, receivers], dim=-1)

    @staticmethod
    def ends(nodes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., K, H) -> sender and receiver features of every ordered pair, each (..., K, K, H)."""
        K = nodes.shape[-2]
        return repeat(nodes, "... j h -> ... j i h", i=K), repeat(nodes, "... i h -> ... j i h", j=K)

    def forward(self, objects: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``objects`` (..., K, F), ``mask`` (..., K, K) bool -> (..., K, K, H)."""
        senders, receivers = self.ends(objects)
        gap = senders - receivers
        first = self.edge(torch.cat([self.pairs(self.node(objects)), gap, gap**2], dim=-1))  # (..., K, K, H)
        weight = mask[..., None].to(first.dtype)
        incoming = (first * weight).sum(-3) / weight.sum(-3).clamp_min(1)  # (..., K, H) mean over senders
        nodes = self.aggregate(incoming)
        return self.edge_out(torch.cat([self.pairs(nodes), first], dim=-1))


class DynamicGraphEncoder(nn.Module):
    """dNRI encoder: prior ``p(z^t | s^{0:t})`` and posterior ``q(z^t | s^{0:T})`` of the interaction edges.

    Args:
        object_features: size of an object's input (its standardised attributes and class one-hot).
        hidden: width of the GNN and of the edge MLPs.
        gru_hidden: state size of the forward (prior) and backward (posterior) GRUs.
    """

    def __init__(self, object_features: int, hidden: int = 64, gru_hidden: int = 64) -> None:
        super().__init__()
        self.embed = PairEmbedding(object_features, hidden)
        self.forward_gru = nn.GRUCell(hidden, gru_hidden)
        self.backward_gru = nn.GRUCell(hidden, gru_hidden)
        self.prior_head = nn.Sequential(nn.Linear(gru_hidden + hidden, hidden), nn.ELU(), nn.Linear(hidden, 1))
        self.posterior_head = nn.Sequential(nn.Linear(2 * gru_hidden + hidden, hidden), nn.ELU(), nn.Linear(hidden, 1))
        for head in (self.prior_head, self.posterior_head):
            nn.init.constant_(head[-1].bias, EDGE_INIT_LOGIT)
        self.gru_hidden = gru_hidden

    def _gru(self, cell: nn.GRUCell, embedding: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        """One GRU step for every pair: embedding (B, K, K, H), h (B, K, K, G) or None -> (B, K, K, G)."""
        K = embedding.shape[1]
        flat = rearrange(embedding, "b j i h -> (b j i) h")
        out = cell(flat, None if h is None else rearrange(h, "b j i g -> (b j i) g"))
        return rearrange(out, "(b j i) g -> b j i g", j=K, i=K)

    def prior_step(
        self, objects: torch.Tensor, valid: torch.Tensor, h: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Prior of one transition from the frame at ``t``: objects (B, K, F), valid (B, K) bool, the forward GRU
        state (B, K, K, G) or None at ``t = 0`` -> ``(logits (B, K, K), new state)``. Used for rollouts."""
        embedding = self.embed(objects, pair_mask(valid))
        h = self._gru(self.forward_gru, embedding, h)
        return rearrange(self.prior_head(torch.cat([h, embedding], -1)), "b j i 1 -> b j i"), h

    def forward(self, objects: torch.Tensor, valid: torch.Tensor) -> EdgeEncoding:
        """``objects`` (B, T + 1, K, F) and ``valid`` (B, T + 1, K) bool over a window -> edges of its ``T`` steps."""
        B, T1, K = valid.shape
        T = T1 - 1
        masks = pair_mask(valid)  # (B, T + 1, K, K)
        embedding = self.embed(objects, masks)  # (B, T + 1, K, K, H)
        forward_states, h = [], None
        for t in range(T):
            h = self._gru(self.forward_gru, embedding[:, t], h)
            forward_states.append(h)
        backward_states, b = [], None
        for t in range(T, -1, -1):  # the state of step t has seen frames t .. T, so the outcome at t + 1 too
            b = self._gru(self.backward_gru, embedding[:, t], b)
            backward_states.append(b)
        forward_h = torch.stack(forward_states, 1)  # (B, T, K, K, G)
        backward_h = torch.stack(backward_states[::-1][:T], 1)  # (B, T, K, K, G)
        now = embedding[:, :T]  # (B, T, K, K, H) the frame each transition starts from
        prior = rearrange(self.prior_head(torch.cat([forward_h, now], -1)), "b t j i 1 -> b t j i")
        posterior = rearrange(self.posterior_head(torch.cat([forward_h, backward_h, now], -1)), "b t j i 1 -> b t j i")
        mask = transition_pairs(valid)
        kl = (bernoulli_kl(posterior, prior) * mask).sum(-2)  # (B, T, K) into each receiver
        out = EdgeEncoding(prior, posterior, mask, kl)
        out.check_shapes(B, T, K)
        return out
