"""What agent i's return, cost and cost threshold mean in MOSDT, defined once from ``team_signal``.

MOSDT conditions agent i on its own return-to-go R^i and safety signal B^i = [C^i-to-go > c^i]
(the paper: agent i's own returns and costs where the task gives them). From the dataset's
``team_signal`` rule:

- ``shared`` (MOS Velocity): every agent's reward and cost are the team's, so R^i = R, C^i = C and
  c^i = kappa; nothing changes against a single-agent DT.
- ``sum`` (MOS Goal): the team's value is the agents' sum and R^i, C^i are agent i's own. Agent i is
  held to an equal share of the limit, c^i = kappa / n (all agents within their share keeps the team
  within kappa). CDT's relabelling works on the team's (return, cost) plane, as the cost-weighted
  sampling does; a relabelled copy's team shifts are split equally, d^i = d / n. An evaluation at a
  team return target f x R_max hands agent i f x its own best dataset return.

Tables always report team return and cost (``mosdb.data.schema.team_signal``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mosdb.data.schema import TEAM_SIGNAL_RULES


@dataclass(frozen=True)
class AgentUnits:
    rule: str
    """``shared`` or ``sum``."""
    team_best: float
    """The dataset's best team return."""
    agent_best: tuple[float, ...]
    """Each agent's best return over the dataset's episodes (its own, or the team's when shared)."""

    def __post_init__(self):
        if self.rule not in TEAM_SIGNAL_RULES:
            raise ValueError(f"unknown team_signal {self.rule!r}; expected one of {sorted(TEAM_SIGNAL_RULES)}")

    @classmethod
    def of(cls, view) -> AgentUnits:
        """From a per-agent view: its team rule, team returns and per-agent returns."""
        agent = np.asarray(view.dataset.agent_returns(), dtype=np.float64)
        return cls(str(view.dataset.team_rule), float(np.max(view.episode_returns)),
                   tuple(float(v) for v in agent.max(axis=0)))

    @property
    def num_agents(self) -> int:
        return len(self.agent_best)

    @property
    def share(self) -> float:
        """The part of a team quantity that is one agent's (1, or 1 / n under ``sum``)."""
        return 1.0 if self.rule == "shared" else 1.0 / self.num_agents

    def threshold(self, cost_limit: float) -> float:
        """c^i, agent i's cost threshold for the team's limit kappa."""
        return cost_limit * self.share

    def targets(self, team_target: float) -> np.ndarray:
        """(n,) per-agent return targets for a team return target."""
        if self.rule == "shared":
            return np.full(self.num_agents, float(team_target))
        fraction = team_target / self.team_best if self.team_best else 0.0
        return fraction * np.asarray(self.agent_best)

    def to_dict(self) -> dict:
        return {"rule": self.rule, "team_best": self.team_best, "agent_best": list(self.agent_best)}

    @classmethod
    def from_dict(cls, data: dict) -> AgentUnits:
        return cls(data["rule"], float(data["team_best"]), tuple(float(v) for v in data["agent_best"]))
