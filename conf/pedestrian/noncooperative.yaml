# Pedestrian policy 'noncooperative': its constructor's defaults as kwargs (safenav.pedestrians.PEDESTRIAN_POLICIES),
# registered by pipelines.config.register_library_defaults.
defaults:
  - /library/pedestrian/noncooperative@_here_
  - _self_
