# Scenario 'noise': the observation corruption safenav.novelty.NOVEL_CONDITIONS['noise'],
# registered by pipelines.config.register_library_defaults.
defaults:
  - /library/scenario/noise@_here_
  - _self_
