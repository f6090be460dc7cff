# One celldepth service on one machine:  docker compose -f docker/compose.yaml up --build
# (podman-compose works the same). REST on :8080, gRPC on :50051.
name: celldepth

services:
  celldepth:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: celldepth:latest
    ports:
      - "8080:8080"     # REST: /v1/complete, /v1/plan, /v1/model, /healthz, /readyz, /metrics
      - "50051:50051"   # gRPC: celldepth.v1.DepthCompletion, grpc.health.v1.Health, reflection
    environment:
      CELLDEPTH_HTTP_HOST: 0.0.0.0
      CELLDEPTH_HTTP_PORT: "8080"
      CELLDEPTH_GRPC_HOST: 0.0.0.0
      CELLDEPTH_GRPC_PORT: "50051"
      CELLDEPTH_THREADS: "2"   # ONNX Runtime threads = the CPU limit below
      # Host names REST answers (not /healthz, /readyz, /metrics): this machine's loopback
      # names by default; add the name or address other machines use to call it
      # ('*' = any; then set a token).
      CELLDEPTH_ALLOWED_HOSTS: ${CELLDEPTH_ALLOWED_HOSTS:-127.0.0.1,localhost,::1}
      CELLDEPTH_SHUTDOWN_GRACE_S: "20"   # drain on SIGTERM; below stop_grace_period
      # Optional bearer token for everything but /healthz, /readyz, /metrics:
      # export CELLDEPTH_API_TOKEN=... before `docker compose up`.
      CELLDEPTH_API_TOKEN: ${CELLDEPTH_API_TOKEN:-}
      # Collect weak-supervision data while the rig works (off unless set):
      # CELLDEPTH_CAPTURE_DIR: /var/lib/celldepth/capture
    volumes:
      - capture:/var/lib/celldepth/capture
    # The image's HEALTHCHECK asks /healthz; readiness (/readyz) is for load balancers.
    restart: unless-stopped
    stop_grace_period: 30s   # SIGTERM drains in-flight requests (20 s) before exit
    read_only: true
    tmpfs:
      - /tmp
    cap_drop: [ALL]
    security_opt:
      - no-new-privileges:true
    deploy:
      resources:
        limits:
          cpus: "2"
          memory: 1g

volumes:
  capture:
