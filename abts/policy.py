"""The public way to use a trained policy: ``abts.policy.load(path)`` gives a callable observation → action.

``load(path, shield=True)`` gives the policy behind its safety filter, called as ``policy(obs, info)``.
The file format and the wrappers live in :mod:`abts.control`; this module is the stable name users import.
"""

from abts.control.policy import Policy, PolicyError, load, save

__all__ = ["Policy", "PolicyError", "load", "save"]
