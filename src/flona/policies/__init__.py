"""FloDiff policies (one LightningModule, variants naive / loc / loc_diff by config), action normalisation
and the reference chunks (validation references and action priors)."""

from flona.policies.flodiff import FloDiffNet, FloDiffPolicy
from flona.policies.normalizer import ActionNormalizer
from flona.policies.priors import route_reference, straight_ahead_reference, straight_line_reference

__all__ = ["ActionNormalizer", "FloDiffNet", "FloDiffPolicy", "route_reference", "straight_ahead_reference",
           "straight_line_reference"]
