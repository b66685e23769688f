root: ${project_root:}        # the checkout
cache: ${paths.root}/cache    # content-addressed stage outputs (git-ignored)
results: ${paths.root}/results
