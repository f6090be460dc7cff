# Cluster-internal address for rig PCs and ingress: http://celldepth:8080, grpc celldepth:50051.
apiVersion: v1
kind: Service
metadata:
  name: celldepth
  labels:
    app.kubernetes.io/name: celldepth
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: celldepth
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
