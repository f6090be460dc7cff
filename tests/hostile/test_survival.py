"""After every hostile case (this module runs last, see conftest): the server still answers
ready on both transports, and its peak memory over the whole suite stayed under 1.5 GiB."""

from __future__ import annotations

from pathlib import Path

import grpc
import httpx
from grpc_health.v1 import health_pb2, health_pb2_grpc

from tests.hostile.conftest import Hostile

PEAK_RSS_LIMIT = 1.5 * 1024**3  # bytes


def vm_hwm(pid: int) -> int:
    """Peak resident set size of process ``pid`` in bytes (VmHWM of /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmHWM in /proc/{pid}/status")


def test_server_is_still_ready_and_stayed_small(
    hostile: Hostile, rest: httpx.Client, channel: grpc.Channel, hostile_last: None
) -> None:
    assert rest.get("/readyz").status_code == 200
    assert rest.get("/v1/model").status_code == 200
    health = health_pb2_grpc.HealthStub(channel)
    answer = health.Check(health_pb2.HealthCheckRequest(service=""), timeout=10)
    assert answer.status == health_pb2.HealthCheckResponse.SERVING
    peak = vm_hwm(hostile.pid)
    print(f"celldepth serve peak RSS over the hostile suite: {peak / 1024**2:.0f} MiB (VmHWM)")
    assert peak <= PEAK_RSS_LIMIT, f"peak RSS {peak / 1024**2:.0f} MiB > 1.5 GiB"
