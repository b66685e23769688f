# joblib's loky processes on this machine: n_jobs of them (-1: all cores).
name: local
address: null
