# An MLflow tracking server (`mlflow server --host 127.0.0.1 --port 5000`):
#   tracking=server tracking.uri=http://HOST:5000
uri: http://127.0.0.1:5000
# null: the server's own artifact store (proxied uploads); a folder path writes there directly.
artifact_root: null
experiment: ${study}
lock_timeout_s: 30
