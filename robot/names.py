"""The names every package shares: the skills and the scene variants.

This module is the bottom of the house: it imports nothing of the project, and the simulator
(``scenes``), the method (``sadiff_core``) and the studio (``app``) all read these tuples
from here.
"""

from __future__ import annotations

__all__ = ["SKILLS", "UNSEEN_SKILLS", "COMPOUND_SKILL", "VARIANTS"]

SKILLS = ("pouring", "pick_place", "pushing", "slide_opening", "hinge_opening")
"""The skills the flow model is trained on, in the order of its skill tokens."""
UNSEEN_SKILLS = ("stacking", "wiping")
"""Skills of the suite that no training demo shows (the paper's unseen-skill table)."""
COMPOUND_SKILL = "compound"
"""The ``skill`` of a compound task: several of the skills above in turn (``scenes.tasks.compound``)."""
VARIANTS = ("train", "background", "instance", "category", "embodiment")
"""Scene variants: the training distribution and the paper's four generalization settings."""
