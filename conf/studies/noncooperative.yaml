# Investigation, not a figure of the paper: Table 1 and the collision comparison with
# a pedestrian that never yields (pedestrian=noncooperative) in training and test.
# A goal-seeking robot never collides with the RVO pedestrian of `table1`, so that
# training distribution cannot show an aware agent colliding less; this one can.
experiment: paper_noncooperative
role: investigation
sweep: ["model=aware,unaware", pedestrian=noncooperative, "+scenario=all"]
seeds: {smoke: 2, quick: 2, paper: 5}
budget:
  smoke: [budget=smoke]
  quick: [budget=quick]
  paper: [budget=paper]
