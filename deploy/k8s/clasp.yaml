# CLASP on Kubernetes: one Deployment + Service per stage; the stateless stages
# (perception, reasoner, judger) scale horizontally; the coordinator is a single-replica
# StatefulSet with a volume for its SQLite task store. One simulator+controller pair
# serves one robot; add a pair per robot and point the coordinator at them.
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
    spec:
      terminationGracePeriodSeconds: 15
      containers:
        - name: simulator
          image: clasp:latest
          command: ["clasp-simulator", "--host=0.0.0.0", "--port=50051"]
          ports: [{containerPort: 50051, name: grpc}]
          readinessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50051"]}
            periodSeconds: 5
          livenessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50051"]}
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
    spec:
      terminationGracePeriodSeconds: 15
      containers:
        - name: controller
          image: clasp:latest
          command: ["clasp-controller", "--host=0.0.0.0", "--port=50052", "--arm=sim", "--sim=simulator:50051"]
          ports: [{containerPort: 50052, name: grpc}]
          readinessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50052"]}
            periodSeconds: 5
          livenessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50052"]}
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
    spec:
      terminationGracePeriodSeconds: 15
      containers:
        - name: perception
          image: clasp:latest
          command: ["clasp-perception", "--host=0.0.0.0", "--port=50053", "--model=/usr/local/share/clasp/model/classifier.yml.gz"]
          ports: [{containerPort: 50053, name: grpc}]
          readinessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50053"]}
            periodSeconds: 5
          livenessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50053"]}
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
    spec:
      terminationGracePeriodSeconds: 15
      containers:
        - name: reasoner
          image: clasp:latest
          command: ["clasp-reasoner", "--host=0.0.0.0", "--port=50054"]
          ports: [{containerPort: 50054, name: grpc}]
          readinessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50054"]}
            periodSeconds: 5
          livenessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50054"]}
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
    spec:
      terminationGracePeriodSeconds: 15
      containers:
        - name: judger
          image: clasp:latest
          command: ["clasp-judger", "--host=0.0.0.0", "--port=50055"]
          ports: [{containerPort: 50055, name: grpc}]
          readinessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50055"]}
            periodSeconds: 5
          livenessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50055"]}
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
    spec:
      terminationGracePeriodSeconds: 30
      containers:
        - name: coordinator
          image: clasp:latest
          command: ["clasp-coordinator", "--host=0.0.0.0", "--port=50050",
                    "--simulator=simulator:50051", "--controller=controller:50052",
                    "--perception=perception:50053", "--reasoner=reasoner:50054",
                    "--judger=judger:50055", "--data_dir=/data"]
          ports: [{containerPort: 50050, name: grpc}]
          volumeMounts: [{name: data, mountPath: /data}]
          readinessProbe:
            exec: {command: ["clasp-health-probe", "--addr=127.0.0.1:50050"]}
            periodSeconds: 5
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
