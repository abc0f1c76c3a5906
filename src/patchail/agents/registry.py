"""The registry of imitation methods: the one list every other module reads.

The command line's ``--method`` choices, the sweep, the report, ``explain`` and the config's
validation all ask this module; none compares method names. A method's class says what it is
(``has_patches``, ``uses_similarity``, ``judges_features``, ``learns_online``, ...).
"""

from __future__ import annotations

from patchail.agents.imitation import ImitationAgent
from patchail.agents.methods import (ROT, BehaviourCloning, IndependentEncoderAIL, PatchAIL, PatchAILB, PatchAILW,
                                     SharedEncoderAIL)
from patchail.config import RL, ConfigError

#: Imitation methods by name, in the order of the paper's tables.
METHODS: dict[str, type[ImitationAgent]] = {
    cls.name: cls for cls in (PatchAIL, PatchAILW, PatchAILB, SharedEncoderAIL, IndependentEncoderAIL, BehaviourCloning,
                              ROT)
}
#: ``patchail train --method`` values.
IMITATION_METHODS: tuple[str, ...] = tuple(METHODS)


def is_imitation(method: str) -> bool:
    """Whether ``method`` names an imitation method (else it is ``rl``, the true reward, or unknown)."""
    return method in METHODS


def check_method(method: str) -> None:
    """A :class:`ConfigError` listing the choices unless ``method`` is ``rl`` or an imitation method."""
    if method != RL and method not in METHODS:
        raise ConfigError(f"config key 'method' must be one of {', '.join((RL, *IMITATION_METHODS))}, got {method!r}")


def method_class(name: str) -> type[ImitationAgent]:
    """The class of imitation method ``name``; a :class:`ConfigError` listing the methods otherwise."""
    check_method(name)
    if name not in METHODS:
        raise ConfigError(f"method {name!r} learns from the true reward, not by imitation; use `patchail rl`")
    return METHODS[name]


def methods_where(**attributes: bool) -> tuple[str, ...]:
    """Names of the methods whose class attributes have the given values, e.g.
    ``methods_where(has_patches=True)``."""
    return tuple(n for n, cls in METHODS.items() if all(getattr(cls, k) == v for k, v in attributes.items()))
