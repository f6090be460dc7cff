"""Static checks that the Dockerfile, compose.yaml and the Kubernetes manifests agree with each
other and with the service's contract (ports, probe paths, non-root user). No server needed."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from celldepth.api.rest.origin import EXEMPT_PATHS
from celldepth.settings import Settings

DOCKER = Path(__file__).resolve().parents[2] / "docker"
HTTP_PORT, GRPC_PORT = 8080, 50051
# Seconds between the end of the server's drain and the orchestrator's SIGKILL, at least.
KILL_MARGIN_S = 5.0
# The oldest Kubernetes the manifests promise to work on (autoscaling/v2 is GA since 1.23).
K8S_VERSION = "1.27.0"


def load_yaml(name: str) -> Any:
    return yaml.safe_load((DOCKER / name).read_text())


@pytest.fixture(scope="module")
def dockerfile() -> str:
    return (DOCKER / "Dockerfile").read_text()


def test_dockerfile_contract(dockerfile: str) -> None:
    assert re.search(r"^ARG BASE_IMAGE=debian:bookworm-slim$", dockerfile, re.M)
    assert re.search(rf"^EXPOSE {HTTP_PORT} {GRPC_PORT}$", dockerfile, re.M)
    users = re.findall(r"^USER (\S+)$", dockerfile, re.M)
    assert users and not users[-1].startswith(("0", "root")), users
    assert "HEALTHCHECK" in dockerfile and "/healthz" in dockerfile
    for name, value in [
        ("CELLDEPTH_HTTP_HOST", "0.0.0.0"),
        ("CELLDEPTH_HTTP_PORT", str(HTTP_PORT)),
        ("CELLDEPTH_GRPC_HOST", "0.0.0.0"),
        ("CELLDEPTH_GRPC_PORT", str(GRPC_PORT)),
    ]:
        assert f"{name}={value}" in dockerfile, name
    assert "torch" not in re.sub(r"#.*", "", dockerfile), "the image must not install torch"


def _container(deployment: dict[str, Any]) -> dict[str, Any]:
    containers = deployment["spec"]["template"]["spec"]["containers"]
    assert len(containers) == 1
    return dict(containers[0])


def test_deployment_probes_and_resources(dockerfile: str) -> None:
    deployment = load_yaml("k8s/deployment.yaml")
    assert deployment["kind"] == "Deployment"
    container = _container(deployment)
    ports = {p["name"]: p["containerPort"] for p in container["ports"]}
    assert ports == {"http": HTTP_PORT, "grpc": GRPC_PORT}
    assert container["readinessProbe"]["httpGet"] == {"path": "/readyz", "port": "http"}
    assert container["livenessProbe"]["httpGet"] == {"path": "/healthz", "port": "http"}
    for kind in ("requests", "limits"):
        assert {"cpu", "memory"} <= set(container["resources"][kind]), kind
    pod = deployment["spec"]["template"]["spec"]
    uid = re.findall(r"^USER (\d+)", dockerfile, re.M)[-1]
    assert pod["securityContext"]["runAsNonRoot"] is True
    assert str(pod["securityContext"]["runAsUser"]) == uid
    env = {e["name"]: e.get("value") for e in container["env"]}
    assert env["CELLDEPTH_HTTP_PORT"] == str(HTTP_PORT)
    assert env["CELLDEPTH_GRPC_PORT"] == str(GRPC_PORT)
    # inference threads must fit the CPU limit, not the node
    assert float(env["CELLDEPTH_THREADS"]) <= float(container["resources"]["limits"]["cpu"])
    selector = deployment["spec"]["selector"]["matchLabels"]
    assert selector.items() <= deployment["spec"]["template"]["metadata"]["labels"].items()


def _grace(env: dict[str, Any]) -> float:
    value = env.get("CELLDEPTH_SHUTDOWN_GRACE_S")
    return float(value if value is not None else Settings.model_fields["shutdown_grace_s"].default)


def test_deployment_drains_before_it_is_killed_and_probes_pass_the_host_check() -> None:
    deployment = load_yaml("k8s/deployment.yaml")
    container = _container(deployment)
    env = {e["name"]: e.get("value") for e in container["env"]}
    kill_after = deployment["spec"]["template"]["spec"]["terminationGracePeriodSeconds"]
    assert _grace(env) + KILL_MARGIN_S <= kill_after, (_grace(env), kill_after)
    # kubelet probes send the pod IP as Host: their paths must be exempt from the Host check
    for probe in ("readinessProbe", "livenessProbe", "startupProbe"):
        assert container[probe]["httpGet"]["path"] in EXEMPT_PATHS, probe
    # clients call the pod by the Service's names, not by a loopback name
    assert env.get("CELLDEPTH_ALLOWED_HOSTS"), "set CELLDEPTH_ALLOWED_HOSTS for the Service"


def test_compose_drains_before_it_is_killed() -> None:
    service = load_yaml("compose.yaml")["services"]["celldepth"]
    stop = re.fullmatch(r"(\d+)s", str(service["stop_grace_period"]))
    assert stop, service["stop_grace_period"]
    assert _grace(service["environment"]) + KILL_MARGIN_S <= int(stop.group(1))


def test_service_and_hpa_point_at_the_deployment() -> None:
    deployment = load_yaml("k8s/deployment.yaml")
    service = load_yaml("k8s/service.yaml")
    hpa = load_yaml("k8s/hpa.yaml")
    labels = deployment["spec"]["template"]["metadata"]["labels"]
    assert service["spec"]["selector"].items() <= labels.items()
    targets = {p["name"]: (p["port"], p["targetPort"]) for p in service["spec"]["ports"]}
    assert targets == {"http": (HTTP_PORT, "http"), "grpc": (GRPC_PORT, "grpc")}
    ref = hpa["spec"]["scaleTargetRef"]
    assert (ref["kind"], ref["name"]) == ("Deployment", deployment["metadata"]["name"])
    assert 1 <= hpa["spec"]["minReplicas"] <= hpa["spec"]["maxReplicas"]


def test_compose_builds_the_dockerfile_and_publishes_both_ports() -> None:
    compose = load_yaml("compose.yaml")
    service = compose["services"]["celldepth"]
    assert service["build"] == {"context": "..", "dockerfile": "docker/Dockerfile"}
    published = {p.split(":")[-1] for p in service["ports"]}
    assert published == {str(HTTP_PORT), str(GRPC_PORT)}
    assert service["environment"]["CELLDEPTH_HTTP_HOST"] == "0.0.0.0"


@pytest.mark.parametrize("name", ["deployment.yaml", "service.yaml", "hpa.yaml"])
def test_manifests_validate_against_the_kubernetes_schema(name: str) -> None:
    """Strict: an unknown or misspelt field (``readinesProbe``) fails, as kubectl would."""
    kubernetes_validate = pytest.importorskip("kubernetes_validate")
    kubernetes_validate.validate(load_yaml(f"k8s/{name}"), K8S_VERSION, strict=True)
