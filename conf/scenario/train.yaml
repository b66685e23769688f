# Scenario 'train': the observation corruption safenav.novelty.NOVEL_CONDITIONS['train'],
# registered by pipelines.config.register_library_defaults.
defaults:
  - /library/scenario/train@_here_
  - _self_
