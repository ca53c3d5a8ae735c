"""Defences: what sits between the attack point and the actuators, behind one protocol.

The protocol (:mod:`asgard.defences.protocol`) is NumPy-only, so the env imports it without torch; the learned
defences (:mod:`asgard.defences.monitor`) import torch and are imported from their module.
"""

from asgard.defences.protocol import Defence, DefenceContext, PassThrough, PolicyOutput, apply_defence

__all__ = ["Defence", "DefenceContext", "PassThrough", "PolicyOutput", "apply_defence"]
