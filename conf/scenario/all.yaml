# Every scenario of safenav.novelty.NOVEL_CONDITIONS, expanded by the sweep into one job each;
# the list is registered by pipelines.config.register_library_defaults.
defaults:
  - /library/scenario/all@_here_
  - _self_
