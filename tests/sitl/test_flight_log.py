"""The flight's MCAP file: every topic written, readable back, JSON as its schema says."""

import json

import numpy as np
from mcap.reader import make_reader

from sitl.flight_log import SCHEMAS, write_flight_mcap


def test_flight_mcap_round_trip(tmp_path):
    t0 = 1.8e9
    plan = {"drones": [{"id": "d1", "tube_m": [0.1, 0.2],
                        "reference": {"t_s": [0.0, 0.05], "p_m": [[0, 0, 1], [0.01, 0, 1]],
                                      "v_mps": [[0, 0, 0]] * 2, "a_mps2": [[0, 0, 0]] * 2}}]}
    true = {"d1": np.column_stack([t0 + np.arange(5) * 0.01, np.zeros((5, 2)), np.ones(5)])}
    onboard = {"d1": [{"t": t0 + 0.02 * k, "p_est": None if k == 1 else [0, 0, 1], "p_ap": [0, 0, 1],
                       "u": [0, 0, 0.1], "setting": "200", "fallback": "soft" if k == 2 else "",
                       "solve_s": 0.001, "late_s": 0.0002, "est_cpu_s": 0.003 * k,
                       "events": ["deadline miss"] if k == 2 else []} for k in range(3)]}
    n = write_flight_mcap(tmp_path / "f.mcap", plan, t0, true, onboard)
    with open(tmp_path / "f.mcap", "rb") as f:
        messages = [(schema.name, channel.topic, message.log_time, json.loads(message.data))
                    for schema, channel, message in make_reader(f).iter_messages()]
    assert len(messages) == n == 1 + 5 + 3 + 3 + 1
    topics = {}
    for schema, topic, _, body in messages:
        assert schema in SCHEMAS
        topics.setdefault(topic, []).append(body)
    assert topics["/d1/plan"][0]["tube_m"] == [0.1, 0.2]
    assert [b["p_m"] for b in topics["/d1/state/estimated"]][1] is None
    assert [b["fallback"] for b in topics["/d1/contract"]] == ["", "", "soft"]
    assert topics["/d1/events"] == [{"events": ["deadline miss"]}]
    assert all(t >= int(t0 * 1e9) - 1 for _, _, t, _ in messages)
