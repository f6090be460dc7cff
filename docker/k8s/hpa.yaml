# Scale on CPU: inference is CPU-bound. Needs metrics-server in the cluster.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: celldepth
  labels:
    app.kubernetes.io/name: celldepth
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: celldepth
  minReplicas: 2
  maxReplicas: 8
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
