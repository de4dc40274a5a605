"""Contact events (design.md §9): the event head's hazards as P(contact by step j), its
targets and loss, and the contact term of contact-aware selection."""

from __future__ import annotations

import torch
import torch.nn.functional as F

CONTACT_EPS = 1e-3


def contact_probability(hazard_logits: torch.Tensor) -> torch.Tensor:
    """Hazard logits [..., H] → P(contact by step j) = 1 − Π_{k≤j} (1 − σ(l_k)), [..., H]."""
    return -torch.expm1(torch.cumsum(F.logsigmoid(-hazard_logits), dim=-1))


def contact_term(contact: torch.Tensor, weight: float, eps: float = CONTACT_EPS) -> torch.Tensor:
    """λ·log(1 − p + ε), the contact part of a selection score: a step the head thinks certain
    to end in contact loses up to λ·log(1/ε) ≈ 6.9 λ, more than the whole range of a trained C
    between 0 and 3 m."""
    return weight * torch.log1p(eps - contact)


def contact_aware(scores: torch.Tensor, contact: torch.Tensor, weight: float, eps: float = CONTACT_EPS) -> torch.Tensor:
    """C + λ·log(1 − p + ε) (:func:`contact_term`)."""
    return scores + contact_term(contact, weight, eps)


def event_targets(contact: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-step contact flags [..., H] of a sequence's own future and its validity mask →
    (hazard target, hazard mask): 1 at the first contact, 0 before it, masked after it and
    after the sequence's end (the outcome is known up to and including the first contact)."""
    contact = contact & mask
    seen_before = (torch.cumsum(contact.long(), dim=-1) - contact.long()) > 0
    return contact.float(), mask & ~seen_before


def event_loss(hazard_logits: torch.Tensor, contact: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of the hazards (discrete-time survival likelihood) on known steps."""
    target, known = event_targets(contact, mask)
    loss = F.binary_cross_entropy_with_logits(hazard_logits, target, reduction="none")
    knownf = known.float()
    return (loss * knownf).sum() / knownf.sum().clamp_min(1)
