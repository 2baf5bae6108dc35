# The data engine (docs/DATA.md) as a Kubernetes Indexed Job: pod i of N runs shard i
# (JOB_COMPLETION_INDEX) of one dataset on a shared volume. Shards are disjoint and
# deterministic, and a pod that is evicted or restarted resumes its shard without duplicating
# samples (completed sample directories are kept, interrupted ones redone), so a retried index
# ends with the same bytes. When the Job is complete, merge and validate once:
#   kubectl -n clasp wait --for=condition=complete job/clasp-data --timeout=24h
#   kubectl -n clasp run clasp-data-merge --rm -i --restart=Never --image=clasp:latest \
#     --overrides='...mount the clasp-dataset claim at /data...' -- \
#     clasp-data merge --out=/data/clasp-dataset
# --num_shards must equal `completions`; change both together (tests/deploy/manifest_test.cc).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: clasp-dataset
  namespace: clasp
spec:
  accessModes: [ReadWriteMany]  # every shard's pod writes its own directory of one volume
  resources:
    requests: {storage: 200Gi}  # ~0.45 MB a sample at 320 px (docs/DATA.md)
---
apiVersion: batch/v1
kind: Job
metadata:
  name: clasp-data
  namespace: clasp
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 8
  backoffLimit: 32  # a retried shard resumes where it stopped
  template:
    metadata:
      labels: {app: clasp-data}
    spec:
      restartPolicy: OnFailure
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: clasp-data
          image: clasp:latest
          imagePullPolicy: IfNotPresent  # a :latest tag is pulled Always by default
          command: ["clasp-data", "generate", "--out=/data/clasp-dataset",
                    "--shard_env=JOB_COMPLETION_INDEX", "--num_shards=16", "--samples=100000",
                    "--seed=1", "--grasps_per_sample=4", "--camera_px=320", "--sensing=realistic",
                    "--threads=2"]
          resources:
            requests: {cpu: "2", memory: 1Gi}
          volumeMounts: [{name: dataset, mountPath: /data}]
      volumes:
        - name: dataset
          persistentVolumeClaim: {claimName: clasp-dataset}
