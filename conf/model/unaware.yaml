# The uncertainty-unaware agent: the baseline, lambda_v = 0 throughout (pipelines.config.build_job).
# model.ensemble is safenav.ensemble.EnsembleConfig()'s defaults, registered by pipelines.config.register_library_defaults.
defaults:
  - /library/model/ensemble@ensemble
  - _self_

name: unaware
uncertainty_aware: false
