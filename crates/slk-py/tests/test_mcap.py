"""The run folder of `slk.train(quick=True)`: the report's shape, and the MCAP episodes read
back with the `mcap` package from PyPI."""

import math
from collections import Counter

from mcap.reader import make_reader

SUFFIXES = ("state", "latent", "input", "packet", "robustness")


def test_report_dict_is_complete(quick_run) -> None:
    report, out = quick_run
    assert {"cells", "headline", "findings", "interpretations", "config"} <= report.keys()
    for cell in report["cells"]:
        assert [s["system"] for s in cell["systems"]] == [1, 2, 3, 4, 5]
        for s in cell["systems"]:
            methods = [n["method"] for n in s["nrmse"]]
            assert "persistence" in methods and "dmdc" in methods
            for n in s["nrmse"]:
                assert all(math.isfinite(v["mean"]) for v in n["values"])
            for c in s["control"]:
                assert 0.0 <= c["score"]["mean"] <= 1.0
    assert (out / "report.md").read_text().startswith("# slk-train report")


def test_mcap_topics_schemas_and_counts(quick_run) -> None:
    report, out = quick_run
    with open(out / "episodes.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.id: s for s in summary.schemas.values()}
        assert {s.name for s in schemas.values()} == {
            "slk.State",
            "slk.Latent",
            "slk.Input",
            "slk.Packet",
            "slk.Robustness",
        }
        assert all(s.encoding == "jsonschema" for s in schemas.values())
        channels = summary.channels.values()
        assert all(c.message_encoding == "json" for c in channels)
        topics = {c.topic for c in channels}
        # The first unit (L5 = 0): proposed, the other normalisation reading, individual and
        # shared with their four controllers, and the DMDc floor, on every system.
        other = {"per-system": "proposed-reference", "reference": "proposed-per-system"}[
            report["config"]["lsk"]["normalisation"]
        ]
        controllers = ("latent-mpc", "decoded-mpc", "decoded-lqr", "oracle-lqr")
        combos = [f"{m}/{k}" for m in ("proposed", other, "individual", "shared") for k in controllers]
        combos.append("dmdc/dmdc-mpc")
        expected = {f"/system{i}/{c}/{s}" for i in range(1, 6) for c in combos for s in SUFFIXES}
        first_goal = report["config"]["goal_weights"][0]
        assert first_goal == 0.0
        assert topics == expected
        counts = Counter()
        import json

        for _schema, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            body = json.loads(message.data)
            assert "k" in body
        stats = summary.statistics
        assert stats is not None and stats.message_count == sum(counts.values())
    for t in expected:
        suffix = t.rsplit("/", 1)[1]
        # 251 steps: states x_0..x_251; one estimate, input and packet per step; the rule's
        # window ends at sample 251, so its robustness is final at the last state.
        want = {"state": 252, "latent": 251, "input": 251, "packet": 251, "robustness": 252}[suffix]
        assert counts[t] == want, (t, counts[t])
