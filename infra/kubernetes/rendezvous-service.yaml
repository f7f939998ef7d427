# The headless Service the pods of the `gpu` pool's Indexed Job join as their subdomain
# (infra/prefect/gpu-kubernetes.json): pod k of job J is J-k.autodrive-p3-rdzv, so every node reaches the main
# node (pod 0) at P3_MAIN_PROCESS_IP=$(JOB_NAME)-0.autodrive-p3-rdzv. Apply once per namespace:
#   kubectl -n autodrive-p3 apply -f infra/kubernetes/rendezvous-service.yaml
apiVersion: v1
kind: Service
metadata:
  name: autodrive-p3-rdzv
spec:
  clusterIP: None                 # headless: DNS records per pod, no load balancing
  publishNotReadyAddresses: true  # pods resolve each other while they start, before any readiness
  selector:
    app.kubernetes.io/name: autodrive-p3
  ports:
    - name: rendezvous
      port: 29500
