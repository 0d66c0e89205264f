"""The guard layer: ContactGuard composes the world model, the failure probe and the gripper trigger into an
online pre-contact monitor, and knows no policy.

Modules, one job each:

- ``contact_guard``: ContactGuard's online decision (``observe`` / ``check``, the rolling latent cache),
  GuardConfig, Decision.
- ``decision_log``: DecisionLog, the JSON-lines record of a guarded run.
- ``directory``: the guard directory and its Hub I/O (guard.json, GuardMetadata, load checks).
- ``model_card``: the guard's model card, filled from guard.json.
- ``parts``: the checks that a world model, probe, trigger and action range fit together.
- ``frames``: camera frames -> the encoder's tensors.
- ``latency``: ``measure_latency``, the encode and decision times of a guard.
"""

from .contact_guard import ContactGuard, Decision, GuardConfig
from .decision_log import DecisionLog
from .directory import GuardMetadata
from .latency import measure_latency

__all__ = ["ContactGuard", "Decision", "DecisionLog", "GuardConfig", "GuardMetadata", "measure_latency"]
