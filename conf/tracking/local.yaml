# An embedded SQLite store inside the project (git-ignored); MLFLOW_TRACKING_URI overrides it.
uri: ${oc.env:MLFLOW_TRACKING_URI,sqlite:///${paths.root}/mlruns/mlflow.db}
artifact_root: ${paths.root}/mlruns/artifacts
experiment: ${study}
# Seconds to wait for a store that another process holds locked before giving up with an error.
lock_timeout_s: 30
