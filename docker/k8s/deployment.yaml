# celldepth Deployment: REST :8080 and gRPC :50051 in one container.
#   kubectl apply -f docker/k8s/
# Set the image to where you pushed it (e.g. registry.example.org/lab/celldepth:0.1.0).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: celldepth
  labels:
    app.kubernetes.io/name: celldepth
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: celldepth
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: celldepth
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM -> the server stops admitting, finishes in-flight requests, exits within
      # CELLDEPTH_SHUTDOWN_GRACE_S (20 s); keep that at least 5 s below this, or the pod is
      # killed mid-drain.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: celldepth
          image: celldepth:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["serve"]
          ports:
            - name: http
              containerPort: 8080
            - name: grpc
              containerPort: 50051
          env:
            - name: CELLDEPTH_HTTP_HOST
              value: 0.0.0.0
            - name: CELLDEPTH_HTTP_PORT
              value: "8080"
            - name: CELLDEPTH_GRPC_HOST
              value: 0.0.0.0
            - name: CELLDEPTH_GRPC_PORT
              value: "50051"
            # Drain time on SIGTERM; below terminationGracePeriodSeconds (30) above.
            - name: CELLDEPTH_SHUTDOWN_GRACE_S
              value: "20"
            # Host names REST answers (probes excepted). Clients here call it by the Service's
            # names (celldepth, celldepth.<namespace>.svc...), so any Host is accepted; list
            # them instead (comma-separated) where browsers can reach it, e.g. via an Ingress.
            - name: CELLDEPTH_ALLOWED_HOSTS
              value: "*"
            # ONNX Runtime threads: the CPU limit below, not the node's core count
            # (a container sees every core of the node in its affinity mask).
            - name: CELLDEPTH_THREADS
              value: "2"
            # Optional bearer token: create the secret first, e.g.
            #   kubectl create secret generic celldepth --from-literal=api-token=...
            - name: CELLDEPTH_API_TOKEN
              valueFrom:
                secretKeyRef:
                  name: celldepth
                  key: api-token
                  optional: true
          # Ready = model loaded and warmed; until then no traffic is routed here.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            initialDelaySeconds: 2
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          # Alive = the process answers; restart only when it stops answering.
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          # Model load + warm-up may take a while on a busy node.
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 2
            failureThreshold: 60
          # One request uses ~1-2 cores for tens of ms at 640x480; the service
          # sizes its ONNX Runtime threads from the CPUs it may use.
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            # To collect training data (CELLDEPTH_CAPTURE_DIR=/var/lib/celldepth/capture),
            # mount a PersistentVolumeClaim here: the root file system is read-only.
            # - name: capture
            #   mountPath: /var/lib/celldepth/capture
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
        # - name: capture
        #   persistentVolumeClaim:
        #     claimName: celldepth-capture
