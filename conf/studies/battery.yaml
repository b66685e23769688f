# The graded novelty battery (issue 24, safenav/battery.py, job kind battery): on each session's clean
# evaluation episodes, every severity level of six conditions (the paper's four, and each mask with a
# value of the other kind: held by the training data or impossible), scored on the same states by the
# summed variance, its parts (ensemble only, one member's dropout only) and a kNN distance in input space,
# with the calibration of P_coll against the training label. Then six shifts beyond the training ranges
# (safenav.battery.SHIFTS: the pedestrian's speed and radius, a turn or a speed change mid-episode, a
# head-on start, the non-cooperative, static and GA3C-CADRL behaviours), each level's episodes driven in
# the shifted environment from the evaluation seeds: the same detectors on those states, and on policy
# the collisions and goals of both models, paired by seed. Under the chosen settings
# (conf/setting/chosen.yaml), both models, on the analysis plan's held-out seeds: at the paper budget the
# sessions are those of table1_chosen (the same configuration and seeds 0-39, so the cache shares them)
# and only the battery jobs are new. Written to results/battery/.
#
# Choices (the levels in safenav.battery.BATTERY, k of the kNN detector in
# pipelines.reporting.battery.CHOSEN_K) are made on the tuning seeds 100+, never on these:
#   python -m pipelines.sweep budget=quick +setting=chosen model=aware,unaware +scenario=clean \
#       'kinds=[battery]' 'seed=range(100,103)' study=battery_tuning
# (the job scores every k of pipelines.kinds.battery.KNN_KS, so choosing k needs no second run).
# Chosen from that run (quick budget, seeds 100-102, both models; tuning numbers, not results):
# - k = 1: mean AUROC over all 26 levels, aware model, 0.81 (k = 1) against 0.79 (k = 5) and 0.76 (k = 20);
#   unaware 0.82, 0.79, 0.76. k = 20 falls behind most under masked position (share 1: 0.77 against 0.93).
# - the levels of safenav.battery.BATTERY, kept as first written: for every condition the mildest level
#   is near chance for the summed variance (AUROC 0.50-0.56) and the kNN detector (k = 1: 0.59-0.69), and the
#   severest saturates the kNN detector (0.92-1.00 but masked velocity 0, a held value: 0.62), so each
#   condition's range spans the detectors' whole response; the variance's own AUROC there reached 0.50
#   (masked velocity 0) to 0.94 (velocity (3, 3) m/s at share 1).
# - the shifts' levels were written before any run of them, as steps outside the training environment
#   (speed 1 m/s, radius 0.5 m, a pedestrian that keeps its course, crossing angles 45-135 degrees); only
#   smoke-size runs on seeds 100-101 checked that they execute. Nothing was chosen from their numbers.
experiment: battery
role: investigation
sweep: ["model=aware,unaware", "+setting=chosen", "+scenario=clean", "kinds=[battery]"]
seeds: {smoke: 2, quick: 3, paper: 40}
budget:
  smoke: [budget=smoke]
  quick: [budget=quick]
  paper: [budget=chosen]   # the sessions of table1_chosen
folder: battery
outputs: [battery]
