"""The expert's car-following rule on the predicted obstacle, as one more control-path input.

``model.idm_prior`` (with ``control_input=predictions`` or ``both``) appends to the control head's
input the brake the expert's IDM interaction term asks for, computed from the network's own (or, with
teacher forcing, the labels') affordances: the lead vehicle (``lead_distance`` less a car length, at
``lead_speed``) or, with the light red or yellow, the stop line (standing), each weighted by its
presence probability:

``brake = clip(a_max * max_k(p_k * (s*_k / gap_k)^2) / B_MAX, 0, 1)``,
``s* = min_gap + max(0, v * headway + v * (v - v_lead) / (2 sqrt(a_max * b_comf)))``.

Why (``experiments/brake_causes``): the expert brakes hard while moving on 0.2 % of its frames, so a
regression on frames fits its gentle braking and none of the rare hard brakes; this input is the same
function of the obstacle in both, so what the head learns from the many gentle frames carries to the
rare close, fast-closing ones.
"""

from __future__ import annotations

import torch

from mtlfd import names

#: The rule-based expert's IDM defaults (``mtlfd.sim.expert.RuleBasedExpert``): comfortable
#: acceleration and braking (m/s^2), time headway (s), standstill gap (m). The models layer does not
#: import the simulator; ``tests/test_idm_prior.py`` keeps these equal to the expert's.
A_MAX, B_COMF, HEADWAY_S, MIN_GAP_M = 2.5, 3.5, 1.2, 3.0
#: Full-brake deceleration (m/s^2) and car length (m) of ``mtlfd.sim.dynamics``.
B_MAX, LENGTH_M = 8.0, 5.0
#: The affordances the prior reads (all in ``names.LABEL_SETS["stop_go"]``).
PRIOR_AFFORDANCES: tuple[str, ...] = (
    "lead_distance",
    "lead_speed",
    "stop_line_distance",
    "light_red",
    "light_yellow",
)


def idm_prior_brake(values: torch.Tensor, presence: torch.Tensor, speed_ms: torch.Tensor) -> torch.Tensor:
    """(B, 1) brake in [0, 1] that the expert's IDM would apply for the predicted obstacle.

    Args:
        values: (B, A) affordances normalised by ``names.affordance_scales()`` (``names.AFFORDANCES``
            order).
        presence: (B, A) probabilities that each affordance's object is there.
        speed_ms: (B,) or (B, 1) ego speed in m/s.
    """
    col = {name: names.AFFORDANCES.index(name) for name in PRIOR_AFFORDANCES}
    raw = values.float() * values.new_tensor(names.affordance_scales()).float()
    v = speed_ms.float().reshape(-1)

    def interaction(gap: torch.Tensor, lead_v: torch.Tensor) -> torch.Tensor:
        closing = v * (v - lead_v) / (2.0 * (A_MAX * B_COMF) ** 0.5)
        s_star = MIN_GAP_M + torch.clamp(v * HEADWAY_S + closing, min=0.0)
        return (s_star / gap.clamp(min=0.1)) ** 2

    lead = presence[:, col["lead_distance"]].float() * interaction(
        raw[:, col["lead_distance"]] - LENGTH_M, raw[:, col["lead_speed"]]
    )
    not_green = (raw[:, col["light_red"]] + raw[:, col["light_yellow"]]).clamp(0.0, 1.0)
    stop = (presence[:, col["stop_line_distance"]].float() * not_green) * interaction(
        raw[:, col["stop_line_distance"]] - 1.0 - 0.5 * LENGTH_M, torch.zeros_like(v)
    )
    return (A_MAX * torch.maximum(lead, stop) / B_MAX).clamp(0.0, 1.0).unsqueeze(1)
