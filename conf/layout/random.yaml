# Every episode drawn at random (the paper's); challenging.yaml and easy.yaml fix start, goal
# and obstacle instead.
name: random
options: null
