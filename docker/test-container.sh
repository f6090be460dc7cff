#!/usr/bin/env bash
# `make test-container`: lint docker/Dockerfile, build it with podman, run the image, and run the
# contract tests (REST + gRPC health/reflection) against the container on 127.0.0.1.
#
# Works as root on a fresh Debian bookworm machine with no Docker engine and no registry: it
# installs podman/runc/debootstrap, makes a Debian base image with debootstrap (cached in
# podman's storage), and keeps every podman workaround HERE, never in the Dockerfile, which
# builds unchanged on an ordinary Docker host.
#
# Environment (all optional):
#   PY                    python with the dev extra            (default .venv/bin/python)
#   CELLDEPTH_BASE_IMAGE  base image to build on instead of the debootstrapped one
#                         (e.g. debian:bookworm-slim where a registry is reachable)
#   KEEP_CONTAINER=1      leave the container running after the tests (for debugging;
#                         the CONTAINERS_CONF it needs is printed)
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PY:-.venv/bin/python}
HADOLINT=${HADOLINT:-$(dirname "$PY")/hadolint}
IMAGE=localhost/celldepth:test
NAME=celldepth-test
DEBOOTSTRAP_BASE=localhost/debian-base:bookworm
BASE=${CELLDEPTH_BASE_IMAGE:-$DEBOOTSTRAP_BASE}
HTTP_PORT=18080
GRPC_PORT=15051
# The server and the tests read the same variables: the tests know the token and the limits.
TOKEN="contract-$(od -An -N8 -tx1 /dev/urandom | tr -d ' \n')"
MAX_BODY_BYTES=$((4 * 1024 * 1024))
QUEUE_SIZE=2
WORKERS=1
BODY_TIMEOUT_S=2

T0=$SECONDS
step() { printf '\n== [%4ds] %s\n' "$((SECONDS - T0))" "$*"; }
die() { printf 'test-container: %s\n' "$*" >&2; exit 1; }

install_tools() {
  local missing=()
  for tool in podman runc debootstrap; do
    command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  [ "$(id -u)" -eq 0 ] || die "needs root to install ${missing[*]} (apt-get)"
  step "apt-get install podman runc debootstrap (missing: ${missing[*]})"
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
    podman runc debootstrap ca-certificates
}

configure_podman() {
  # crun fails on these hosts (hybrid cgroups, rlimits): runc with the host's hard limits,
  # cgroupfs, and a file event log (no systemd/journald here).
  local nofile nproc
  nofile=$(ulimit -Hn)
  nproc=$(ulimit -Hu)
  [ "$nproc" = unlimited ] || [ "$nproc" -gt 32768 ] && nproc=32768
  [ "$nofile" = unlimited ] && nofile=1048576
  CONF_DIR=$(mktemp -d)
  cat >"$CONF_DIR/containers.conf" <<EOF
[containers]
default_ulimits = ["nofile=$nofile:$nofile", "nproc=$nproc:$nproc"]
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
EOF
  export CONTAINERS_CONF="$CONF_DIR/containers.conf"
}

make_base() {
  # A Debian base without a registry: debootstrap + import, cached in podman's storage.
  [ "$BASE" = "$DEBOOTSTRAP_BASE" ] || return 0
  if podman image exists "$BASE"; then
    step "base image $BASE (cached)"
    return 0
  fi
  step "debootstrap bookworm -> $BASE"
  local root
  root=$(mktemp -d)
  debootstrap --variant=minbase --include=ca-certificates bookworm "$root"
  # This machine's proxy CA, so that pip inside the build can reach the package index.
  cp /usr/local/share/ca-certificates/*.crt "$root/usr/local/share/ca-certificates/" 2>/dev/null || true
  chroot "$root" update-ca-certificates
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
  tar -C "$root" -c . | podman import --change 'CMD ["/bin/bash"]' - "$BASE"
  rm -rf "$root"
}

port_free() {
  "$PY" - "$1" <<'EOF'
import socket, sys
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server does: TIME_WAIT is fine
try:
    s.bind(("127.0.0.1", int(sys.argv[1])))
except OSError:
    sys.exit(1)
EOF
}

cleanup() {
  local rc=$?
  if [ "$rc" -ne 0 ] && podman container exists "$NAME" 2>/dev/null; then
    echo "--- last container log lines ---" >&2
    podman logs --tail 40 "$NAME" >&2 || true
  fi
  if [ "${KEEP_CONTAINER:-0}" != 1 ]; then
    podman rm -f -t 2 "$NAME" >/dev/null 2>&1 || true
  fi
  if [ "${KEEP_CONTAINER:-0}" = 1 ]; then
    echo "CONTAINERS_CONF=${CONTAINERS_CONF:-} (kept)"
  else
    rm -rf "${CONF_DIR:-/nonexistent}"
  fi
  printf '\n== [%4ds] test-container %s\n' "$((SECONDS - T0))" "$([ "$rc" -eq 0 ] && echo passed || echo FAILED)"
}

wait_ready() {
  # /readyz answers 200 once the model is loaded and warmed; give up after $1 seconds.
  local deadline=$((SECONDS + $1))
  until "$PY" -c "import urllib.request as r; r.urlopen('http://127.0.0.1:$HTTP_PORT/readyz', timeout=2)" 2>/dev/null; do
    [ "$(podman inspect -f '{{.State.Running}}' "$NAME")" = true ] || die "container exited before ready"
    [ "$SECONDS" -lt "$deadline" ] || die "not ready after $1 s"
    sleep 1
  done
}

check_image() {
  # Non-root, no torch, HEALTHCHECK present and passing.
  local uid
  uid=$(podman exec "$NAME" id -u)
  [ "$uid" != 0 ] || die "container runs as root"
  podman exec "$NAME" python -c "import importlib.util as u, sys; sys.exit(u.find_spec('torch') is not None)" \
    || die "torch is installed in the image"
  [ -n "$(podman image inspect -f '{{.Config.Healthcheck}}' "$IMAGE")" ] || die "image has no HEALTHCHECK"
  podman healthcheck run "$NAME" || die "HEALTHCHECK failed"
  # A model in the source tree must be in the image too (package data survives the install).
  local network
  network=$("$PY" -c "import json, urllib.request as r; print(json.load(r.urlopen('http://127.0.0.1:$HTTP_PORT/readyz'))['network_available'])")
  if [ -f service/models/celldepth-default.onnx ] && [ "$network" != True ]; then
    die "service/models/celldepth-default.onnx exists but the container has no network model"
  fi
  echo "uid=$uid, no torch, HEALTHCHECK ok, network model: $network"
}

check_grpc() {
  # grpcurl's first two commands, in Python: Health/Check, then reflection `list`.
  "$PY" - "127.0.0.1:$GRPC_PORT" <<'EOF'
import sys
import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc
with grpc.insecure_channel(sys.argv[1]) as channel:
    health = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(), timeout=10)
    request = reflection_pb2.ServerReflectionRequest(list_services="")
    stub = reflection_pb2_grpc.ServerReflectionStub(channel)
    answer = next(iter(stub.ServerReflectionInfo(iter([request]), timeout=10)))
names = sorted(s.name for s in answer.list_services_response.service)
print("gRPC health:", health_pb2.HealthCheckResponse.ServingStatus.Name(health.status), "services:", *names)
if health.status != health_pb2.HealthCheckResponse.SERVING or "celldepth.v1.DepthCompletion" not in names:
    sys.exit("gRPC health/reflection check failed")
EOF
}

check_logs() {
  # JSON logs, one line per request, and no error logged while the contract tests ran.
  podman logs "$NAME" 2>&1 | "$PY" -c '
import json, sys
lines = [ln for ln in sys.stdin.read().splitlines() if ln.strip()]
records = []
for ln in lines:
    try:
        records.append(json.loads(ln))
    except ValueError:
        sys.exit(f"not a JSON log line: {ln[:200]}")
access = [r for r in records if r.get("logger") == "celldepth.access" and r.get("request_id")]
errors = [r for r in records if r.get("level") in ("error", "critical")]
print(f"{len(records)} JSON log lines, {len(access)} request lines, {len(errors)} errors")
if not access:
    sys.exit("no per-request log lines with a request_id")
if errors:
    sys.exit("errors logged: " + json.dumps(errors[:3])[:1000])
'
}

check_graceful_stop() {
  # SIGTERM (via tini) must drain and exit 0, well within the grace period.
  local start=$SECONDS code
  podman stop -t 30 "$NAME" >/dev/null 2> >(grep -v 'systemd connection' >&2)
  code=$(podman inspect -f '{{.State.ExitCode}}' "$NAME")
  echo "stopped in $((SECONDS - start)) s, exit code $code"
  [ "$code" -eq 0 ] || die "container exit code $code after SIGTERM (expected 0: graceful shutdown)"
}

main() {
  [ -x "$PY" ] || die "$PY not found: run 'make test-container' (creates .venv) or set PY"
  trap cleanup EXIT
  step "hadolint (warning level) docker/Dockerfile"
  "$HADOLINT" --failure-threshold warning docker/Dockerfile
  install_tools
  configure_podman
  podman rm -f -t 2 "$NAME" >/dev/null 2>&1 || true
  for port in "$HTTP_PORT" "$GRPC_PORT"; do
    port_free "$port" || die "port $port on 127.0.0.1 is in use"
  done
  make_base

  step "podman build (BASE_IMAGE=$BASE)"
  # --format docker keeps HEALTHCHECK (the OCI format drops it); host network reaches the index.
  # The build stage gets a tag too, so that pruning superseded images keeps its layer cache.
  local build_args=(--format docker --network host --build-arg BASE_IMAGE="$BASE" -f docker/Dockerfile)
  podman build "${build_args[@]}" --target build -t "$IMAGE-build" .
  podman build "${build_args[@]}" -t "$IMAGE" .
  podman image prune -f >/dev/null
  echo "image size: $(podman image inspect -f '{{.Size}}' "$IMAGE" | awk '{printf "%.0f MB", $1 / 1e6}')"

  step "podman run $IMAGE (REST 127.0.0.1:$HTTP_PORT, gRPC 127.0.0.1:$GRPC_PORT)"
  # Locked down as in docker/k8s/deployment.yaml: read-only root, writable /tmp only, no capabilities.
  podman run -d --name "$NAME" --network host \
    --read-only --tmpfs /tmp --cap-drop ALL --security-opt no-new-privileges \
    -e CELLDEPTH_HTTP_HOST=127.0.0.1 -e CELLDEPTH_HTTP_PORT="$HTTP_PORT" \
    -e CELLDEPTH_GRPC_HOST=127.0.0.1 -e CELLDEPTH_GRPC_PORT="$GRPC_PORT" \
    -e CELLDEPTH_API_TOKEN="$TOKEN" -e CELLDEPTH_MAX_BODY_BYTES="$MAX_BODY_BYTES" \
    -e CELLDEPTH_QUEUE_SIZE="$QUEUE_SIZE" -e CELLDEPTH_WORKERS="$WORKERS" \
    -e CELLDEPTH_BODY_TIMEOUT_S="$BODY_TIMEOUT_S" \
    "$IMAGE" >/dev/null 2> >(grep -v 'systemd connection' >&2)
  # (podman cannot schedule the HEALTHCHECK timer without systemd; check_image runs it by hand)
  wait_ready 180
  step "image checks"
  check_image
  check_grpc

  step "contract tests against the container"
  local tests_rc=0
  CELLDEPTH_BASE_URL="http://127.0.0.1:$HTTP_PORT" CELLDEPTH_GRPC_TARGET="127.0.0.1:$GRPC_PORT" \
    CELLDEPTH_API_TOKEN="$TOKEN" CELLDEPTH_MAX_BODY_BYTES="$MAX_BODY_BYTES" \
    CELLDEPTH_QUEUE_SIZE="$QUEUE_SIZE" CELLDEPTH_BODY_TIMEOUT_S="$BODY_TIMEOUT_S" OMP_NUM_THREADS=1 \
    "$PY" -m pytest tests/contract -m contract -q -p no:cacheprovider || tests_rc=$?

  step "container logs"
  check_logs || tests_rc=1

  # Also after failed tests: the shutdown path is part of what the container must do right.
  if [ "${KEEP_CONTAINER:-0}" = 1 ]; then
    echo "KEEP_CONTAINER=1: $NAME left running (podman logs $NAME; podman rm -f $NAME)"
  else
    step "graceful stop (SIGTERM)"
    check_graceful_stop
  fi
  [ "$tests_rc" -eq 0 ] || die "contract tests or log checks failed (exit code $tests_rc)"
}

main "$@"
