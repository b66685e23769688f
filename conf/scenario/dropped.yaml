# Scenario 'dropped': the observation corruption safenav.novelty.NOVEL_CONDITIONS['dropped'],
# registered by pipelines.config.register_library_defaults.
defaults:
  - /library/scenario/dropped@_here_
  - _self_
