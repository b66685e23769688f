# The paper's local-minima study, easy case: a static obstacle on the straight line
# from the start to the goal, far from the start (6 m of 10). Every episode the same.
# Use with pedestrian=static.
name: easy
options:
  robot_position: [0.0, 0.0]
  robot_goal: [10.0, 0.0]
  pedestrian_position: [6.0, 0.0]
  pedestrian_goal: [6.0, 0.0]
