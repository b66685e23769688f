root: ${project_root:}        # the checkout
cache: ${paths.root}/cache    # content-addressed stage outputs (git-ignored)
results: ${paths.root}/results
# Outputs (cache, tracking store, MLflow artifacts, results) must lie inside the
# checkout or the system temp folder; true allows any location, e.g. a shared
# cluster folder: paths.allow_external=true paths.cache=/scratch/me/safenav-cache
allow_external: false
