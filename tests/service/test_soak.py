"""benchmarks/soak.py, briefly: a real server, both transports, the request mix; every invalid
request is refused with a 4xx, no answer is a 5xx, and the report has its windows. The soak's
own figures (30 minutes) are in benchmarks/results/soak.md; no timing is checked here."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks import soak


def test_a_short_soak_answers_no_5xx_and_refuses_every_invalid_request(tmp_path: Path) -> None:
    out = tmp_path / "soak"
    args = ["--minutes", "0.25", "--window-min", "0.125", "--rss-every-s", "1", "--queue-size", "2"]
    code = soak.main([*args, "--out", str(out)])
    res = json.loads(out.with_suffix(".json").read_text())
    total = res["total"]
    assert total["requests"] > 0 and total["2xx"] > 0 and total["4xx"] > 0, total
    assert total["5xx"] == 0 and total["invalid_accepted"] == 0 and total["valid_refused"] == 0
    assert res["server_alive_at_end"] and len(res["windows"]) == 2
    for window in res["windows"]:
        assert window["rest_p50_ms"] is not None and window["grpc_p50_ms"] is not None, window
    assert code == (0 if res["passed"] else 1)  # the exit status says whether it passed
    assert "| window (min) |" in out.with_suffix(".md").read_text()
