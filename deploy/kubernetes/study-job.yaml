# A study as a Kubernetes Indexed Job: each pod runs one shard, chosen by
# JOB_COMPLETION_INDEX (0 .. completions-1) with the shard count passed as
# --shards, which must equal `completions`. Every pod writes under the same
# ReadWriteMany volume; a pod that is retried skips the cells whose report
# is already complete. When the Job has succeeded, merge from any pod or
# machine that mounts the volume:
#
#   kubectl apply -f deploy/kubernetes/study-job.yaml
#   kubectl wait --for=condition=complete job/cleanbot-study --timeout=24h
#   sim study merge /studies/perception_sensitivity
#
# The image is the repository built with `cargo build --release` (sim at
# /cleanbot/target/release/sim, the repository at /cleanbot); build and push
# it as your cluster expects, and set `image` below.
apiVersion: batch/v1
kind: Job
metadata:
  name: cleanbot-study
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: study
          image: registry.example.com/cleanbot:latest
          workingDir: /cleanbot
          command:
            - /cleanbot/target/release/sim
            - study
            - studies/perception_sensitivity.toml
            - --out
            - /studies/perception_sensitivity
            - --shards
            - "8"
            - --workers
            - "2"
            - --quiet
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: studies
              mountPath: /studies
      volumes:
        - name: studies
          persistentVolumeClaim:
            claimName: cleanbot-studies
