# CLASP on Kubernetes: one Deployment + Service per stage; the stateless stages
# (perception, reasoner, judger) scale horizontally; the coordinator is a single-replica
# StatefulSet with a volume for its SQLite task store. One simulator+controller pair
# serves one robot; add a pair per robot and point the coordinator at them.
# The image is clasp:latest (docker/Dockerfile or docker/Dockerfile.runtime; docs/DEPLOY.md):
# load it into the cluster's nodes or push it to a registry and change `image:`. Pods run as
# the image's user clasp (uid 10001); probes are Kubernetes' gRPC probes (v1.24+) on each
# service's grpc.health.v1 status. tests/deploy/manifest_test.cc checks this file against
# the binaries' flags.
# Every pod serves Prometheus metrics on its port named `metrics` (9464, /metrics), announced
# with prometheus.io/* annotations for annotation-based scrape configs (docs/METRICS.md).
#   kubectl apply -f deploy/k8s/clasp.yaml
apiVersion: v1
kind: Namespace
metadata:
  name: clasp
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: simulator
  namespace: clasp
spec:
  replicas: 1
  selector:
    matchLabels: {app: simulator}
  template:
    metadata:
      labels: {app: simulator}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 15
      containers:
        - name: simulator
          image: clasp:latest
          imagePullPolicy: IfNotPresent  # a :latest tag is pulled Always by default
          command: ["clasp-simulator", "--host=0.0.0.0", "--port=50051", "--metrics_port=9464"]
          ports: [{containerPort: 50051, name: grpc}, {containerPort: 9464, name: metrics}]
          readinessProbe:
            grpc: {port: 50051, service: clasp.v1.SimulatorService}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051, service: clasp.v1.SimulatorService}
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: {cpu: 250m, memory: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: simulator
  namespace: clasp
spec:
  selector: {app: simulator}
  ports: [{port: 50051, targetPort: grpc, name: grpc}]
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: controller
  namespace: clasp
spec:
  replicas: 1
  selector:
    matchLabels: {app: controller}
  template:
    metadata:
      labels: {app: controller}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 15
      containers:
        - name: controller
          image: clasp:latest
          imagePullPolicy: IfNotPresent  # a :latest tag is pulled Always by default
          command: ["clasp-controller", "--host=0.0.0.0", "--port=50052", "--metrics_port=9464", "--arm=sim", "--sim=simulator:50051"]
          ports: [{containerPort: 50052, name: grpc}, {containerPort: 9464, name: metrics}]
          readinessProbe:
            grpc: {port: 50052, service: clasp.v1.ControllerService}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50052, service: clasp.v1.ControllerService}
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: {cpu: 250m, memory: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: controller
  namespace: clasp
spec:
  selector: {app: controller}
  ports: [{port: 50052, targetPort: grpc, name: grpc}]
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: perception
  namespace: clasp
spec:
  replicas: 2
  selector:
    matchLabels: {app: perception}
  template:
    metadata:
      labels: {app: perception}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 15
      containers:
        - name: perception
          image: clasp:latest
          imagePullPolicy: IfNotPresent  # a :latest tag is pulled Always by default
          command: ["clasp-perception", "--host=0.0.0.0", "--port=50053", "--metrics_port=9464"]
          ports: [{containerPort: 50053, name: grpc}, {containerPort: 9464, name: metrics}]
          readinessProbe:
            grpc: {port: 50053, service: clasp.v1.PerceptionService}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50053, service: clasp.v1.PerceptionService}
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: {cpu: 250m, memory: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: perception
  namespace: clasp
spec:
  selector: {app: perception}
  ports: [{port: 50053, targetPort: grpc, name: grpc}]
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: reasoner
  namespace: clasp
spec:
  replicas: 2
  selector:
    matchLabels: {app: reasoner}
  template:
    metadata:
      labels: {app: reasoner}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 15
      containers:
        - name: reasoner
          image: clasp:latest
          imagePullPolicy: IfNotPresent  # a :latest tag is pulled Always by default
          command: ["clasp-reasoner", "--host=0.0.0.0", "--port=50054", "--metrics_port=9464"]
          ports: [{containerPort: 50054, name: grpc}, {containerPort: 9464, name: metrics}]
          readinessProbe:
            grpc: {port: 50054, service: clasp.v1.ReasonerService}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50054, service: clasp.v1.ReasonerService}
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: {cpu: 250m, memory: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: reasoner
  namespace: clasp
spec:
  selector: {app: reasoner}
  ports: [{port: 50054, targetPort: grpc, name: grpc}]
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: judger
  namespace: clasp
spec:
  replicas: 2
  selector:
    matchLabels: {app: judger}
  template:
    metadata:
      labels: {app: judger}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 15
      containers:
        - name: judger
          image: clasp:latest
          imagePullPolicy: IfNotPresent  # a :latest tag is pulled Always by default
          command: ["clasp-judger", "--host=0.0.0.0", "--port=50055", "--metrics_port=9464"]
          ports: [{containerPort: 50055, name: grpc}, {containerPort: 9464, name: metrics}]
          readinessProbe:
            grpc: {port: 50055, service: clasp.v1.JudgerService}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50055, service: clasp.v1.JudgerService}
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: {cpu: 250m, memory: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: judger
  namespace: clasp
spec:
  selector: {app: judger}
  ports: [{port: 50055, targetPort: grpc, name: grpc}]
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: coordinator
  namespace: clasp
spec:
  serviceName: coordinator
  replicas: 1
  selector:
    matchLabels: {app: coordinator}
  template:
    metadata:
      labels: {app: coordinator}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464", prometheus.io/path: /metrics}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 30
      containers:
        - name: coordinator
          image: clasp:latest
          imagePullPolicy: IfNotPresent  # a :latest tag is pulled Always by default
          command: ["clasp-coordinator", "--host=0.0.0.0", "--port=50050", "--metrics_port=9464",
                    "--simulator=simulator:50051", "--controller=controller:50052",
                    "--perception=perception:50053", "--reasoner=reasoner:50054",
                    "--judger=judger:50055", "--data_dir=/data"]
          ports: [{containerPort: 50050, name: grpc}, {containerPort: 9464, name: metrics}]
          volumeMounts: [{name: data, mountPath: /data}]
          readinessProbe:
            grpc: {port: 50050, service: clasp.v1.CoordinatorService}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50050, service: clasp.v1.CoordinatorService}
            periodSeconds: 10
            failureThreshold: 3
  volumeClaimTemplates:
    - metadata: {name: data}
      spec:
        accessModes: [ReadWriteOnce]
        resources: {requests: {storage: 1Gi}}
---
apiVersion: v1
kind: Service
metadata:
  name: coordinator
  namespace: clasp
spec:
  selector: {app: coordinator}
  ports: [{port: 50050, targetPort: grpc, name: grpc}]
