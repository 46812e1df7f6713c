"""tools/bench.py's update and network-switch measurements: what they measure, on small runs."""

from __future__ import annotations

import json

import tools.bench as bench
from abts.training.config import preset


def test_the_bench_measures_every_presets_update():
    """paper, td3 as shipped (the invariant layout) and td3 on the paper's 40 inputs, each with its own floor."""
    names = {name: (preset_name, observation) for name, preset_name, _, observation in bench.UPDATES}
    assert {"paper", "td3", "td3_obs40"} <= set(names)
    assert preset("td3").observation == "invariant" and names["td3"] == ("td3", None)
    assert names["td3_obs40"] == ("td3", "paper")
    td3, td3_40 = preset("td3"), preset("td3", observation="paper")
    wide = bench.update_flops(td3.agent_config(), 110, td3.batch_size)
    narrow = bench.update_flops(td3_40.agent_config(), 40, td3_40.batch_size)
    assert wide > narrow  # the wider first layers cost more products
    # the invariant layout's extra products: 70 more inputs into the first layers (400 wide in actor and critics)
    batch = td3.batch_size
    forward_extra = 2 * batch * 70 * 400
    critic_step_extra = td3.critics * 2 * forward_extra  # forward and dW of each critic's first layer
    target_extra = forward_extra * (1 + td3.critics)
    actor_step_extra = 3 * forward_extra / td3.policy_delay  # the actor's forward and dW, the critic's forward
    assert wide - narrow == target_extra + critic_step_extra + actor_step_extra


def test_the_switch_measurement_counts_sumo_starts():
    """A reset that switches networks restarts SUMO; a draw of the network already running does not."""
    costs = json.loads(bench._switch_cost("intersection", episodes=6, steps=3))
    assert costs["switch_reset_ms"] > costs["same_reset_ms"] > 0
    assert costs["choice_sumo_starts"] == costs["choice_network_changes"]


def test_the_vector_split_and_the_reads_are_measured_on_real_runs():
    """A vectorised round splits into the stepper's libsumo part and the rest; both ways of reading the cars run."""
    split = json.loads(bench._vector_split("sumo_nets/intersection.net.xml", 64, 4))
    assert 0 < split["stepper_us"] < split["round_us"]
    single = json.loads(bench._single_split("sumo_nets/intersection.net.xml", 64))
    assert 0 < single["stepper_us"] < single["round_us"]
    reads = json.loads(bench._reads("sumo_nets/intersection.net.xml", 64, 4))
    assert reads["getters_us"] > 0 and reads["subscriptions_us"] > 0


def test_the_env_ratios_keep_rates_and_round_times_apart():
    """The ceiling is K copies over the stepper's µs; a round's µs is never read as a rate."""
    figures = {
        "bare_libsumo_steps_per_s": 100_000.0,
        "bare_libsumo_K32_scenario_steps_per_s": 200_000.0,
        "vector_env_K32_scenario_steps_per_s": 40_000.0,
        "vector_env_K32_round_us": 800.0,
        "vector_env_K32_stepper_us": 400.0,
        "env_K1_round_us": 100.0,
        "env_K1_stepper_us": 50.0,
        "step_and_read_K32_getters_us": 200.0,
        "step_and_read_K32_subscriptions_us": 250.0,
    }
    out = bench._env_ratios(figures)
    assert out["vector_env_K32 / bare"] == 0.4 and out["vector_env_K32 / bare_libsumo_K32"] == 0.2
    assert out["vector_env_K32 stepper share of a round"] == 0.5
    assert out["vector_env_K32 ceiling (stepper alone) / bare"] == 32 / 400e-6 / 100_000
    assert out["env_K1 ceiling (stepper alone) / bare"] == 1 / 50e-6 / 100_000
    assert out["reads K32: subscriptions / getters"] == 1.25
    assert not any("round_us" in key or "stepper_us /" in key for key in out)


def test_the_filter_measurement_drives_the_shipped_policy_in_its_own_layout():
    """The shipped intersection policy reads the invariant layout: the measurement's environment must give it."""
    from conftest import net_path

    figures = json.loads(bench._shield_cost(str(net_path("intersection")), 60, "shield", "pretrained"))
    assert figures["policy_us_per_step"] > 0 and 0.0 <= figures["shield_rate"] <= 1.0
