"""What a task declares about its symmetry: the group, and how it acts on what the agent sees and does.

Observations are dicts of arrays. An array with three dimensions (C, H, W) is an image: g moves
its pixels exactly (:func:`groups.transform_image`) and transforms its channels by the declared
representation (trivial for RGB or depth). Any other array is a vector that transforms by its
declared representation, and so does the action. The physics-state map is what the symmetry audit
uses to build the mirrored or rotated scene.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from groups import Group, GroupElement, Representation, transform_image


@dataclass(frozen=True)
class Symmetry:
    group: Group
    action: Representation
    observation: Mapping[str, Representation]
    # (g, physics state) → the state of the transformed scene; None where the task has no audit
    state: Callable[[GroupElement, Any], Any] | None = field(default=None, compare=False)

    def __post_init__(self):
        named = {"action": self.action, **{f"observation[{k!r}]": r for k, r in self.observation.items()}}
        for name, rho in named.items():
            if rho.group is not self.group:
                raise ValueError(
                    f"the {name} representation is of {rho.group}, the symmetry's group is {self.group}"
                )

    def transform_action(self, g: GroupElement, action: np.ndarray) -> np.ndarray:
        return np.asarray(action) @ self.action(g).T.astype(np.asarray(action).dtype)

    def transform_observation(self, g: GroupElement, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {}
        for key, value in obs.items():
            rho = self.observation[key]
            if value.ndim == 3:
                out[key] = transform_image(g, value, rho)
            else:
                out[key] = value @ rho(g).T.astype(value.dtype)
        return out

    def restrict(self, subgroup: Group) -> "Symmetry":
        """The same symmetry seen through a subgroup (C_1: no symmetry, the Dreamer+ ablation)."""
        if subgroup is self.group:
            return self
        embedding = self.group.embedding(subgroup)
        state = None if self.state is None else (lambda h, s, _e=embedding, _f=self.state: _f(_e[h.index], s))
        return Symmetry(
            subgroup,
            self.action.restrict(subgroup),
            {k: r.restrict(subgroup) for k, r in self.observation.items()},
            state,
        )
