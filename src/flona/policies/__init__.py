"""FloDiff policies (one LightningModule, variants naive / loc / loc_diff by config) and action normalisation."""

from flona.policies.flodiff import FloDiffNet, FloDiffPolicy, straight_line_reference
from flona.policies.normalizer import ActionNormalizer

__all__ = ["ActionNormalizer", "FloDiffNet", "FloDiffPolicy", "straight_line_reference"]
