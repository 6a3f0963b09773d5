# precritic across machines: one study as a Kubernetes Indexed Job, one shard per index.
#
# Each pod runs `precritic run --shard 4` (the shard count; the index comes from the
# JOB_COMPLETION_INDEX that an Indexed Job gives each pod) into its own run directory on a shared
# volume. A failed index is retried on its own (backoffLimitPerIndex) and resumes its run
# directory; when all indices completed, `precritic merge` joins them (the merge Job at the end, or
# by hand: `precritic merge /results/shards/* --out /results/merged`).
#
# Change together: `completions` and `parallelism` in the Job, and the count after `--shard`.
# Model endpoints and environment pools: the ConfigMap. API keys: the Secret (never in the
# ConfigMap; precritic reads them from the environment and never writes them to results).
# Validated offline by tests/shard.rs against the Kubernetes schemas (kubernetes-validate).
apiVersion: v1
kind: ConfigMap
metadata:
  name: precritic-config
data:
  # precritic's model configuration (precritic.toml): endpoints, prices, retry settings.
  precritic.toml: |
    [retry]
    backoff_max_s = 60.0
  # One OSWorld server per line for this study's pool (read with --osworld-urls-file).
  osworld-urls.txt: |
    http://osworld-0.osworld:5000
    http://osworld-1.osworld:5000
---
apiVersion: v1
kind: Secret
metadata:
  name: precritic-keys
type: Opaque
stringData:
  OPENAI_API_KEY: "replace-me"
---
apiVersion: batch/v1
kind: Job
metadata:
  name: precritic-study
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 3
  maxFailedIndexes: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: precritic
          image: precritic:latest
          args:
            - run
            - --shard
            - "4"
            - --env
            - osworld
            - --osworld-urls-file
            - /config/osworld-urls.txt
            - --agent
            - ui-tars-1.5:http://ui-tars.models:8000/v1
            - --critics
            - none,gpt-4o
            - --seeds
            - "3"
            - --config
            - /config/precritic.toml
            - --run-dir
            - /results/shards/$(JOB_COMPLETION_INDEX)
          envFrom:
            - secretRef:
                name: precritic-keys
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: config
              mountPath: /config
              readOnly: true
            - name: results
              mountPath: /results
      volumes:
        - name: config
          configMap:
            name: precritic-config
        - name: results
          persistentVolumeClaim:
            claimName: precritic-results
---
# After precritic-study completed: join the shards into one run directory.
apiVersion: batch/v1
kind: Job
metadata:
  name: precritic-merge
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: precritic:latest
          command: ["sh", "-c"]
          args:
            - precritic merge /results/shards/* --out /results/merged
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: precritic-results
