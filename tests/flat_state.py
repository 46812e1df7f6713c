"""An agent's flat Adam state (abts.agent.backprop.FlatParameters) as the per-parameter state a plain torch Adam
over ``module.parameters()`` holds: what the reference updates of tests/test_ddpg.py load."""

from __future__ import annotations

import copy


def per_parameter_adam_state(optimizer, flat) -> dict:
    state = copy.deepcopy(optimizer.state_dict())
    count = 2 * len(flat.layers)
    moments = state["state"].get(0)
    per_parameter = {}
    if moments:
        unpacked = {key: flat.unpack(moments[key]) for key in ("exp_avg", "exp_avg_sq")}
        per_parameter = {
            i: {"step": moments["step"].clone(), **{key: unpacked[key][i] for key in unpacked}} for i in range(count)
        }
    return {"state": per_parameter, "param_groups": [dict(state["param_groups"][0], params=list(range(count)))]}
