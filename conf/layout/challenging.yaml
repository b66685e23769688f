# The paper's local-minima study, challenging case: the static obstacle close to the
# start (2 m of 10), so the goal-seeking primitives all lead into it at first.
# Use with pedestrian=static.
name: challenging
options:
  robot_position: [0.0, 0.0]
  robot_goal: [10.0, 0.0]
  pedestrian_position: [2.0, 0.0]
  pedestrian_goal: [2.0, 0.0]
