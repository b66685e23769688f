# Table 1, the collision comparison and the claims under the settings the diagnosis chose
# (conf/setting/chosen.yaml, chosen on the tuning seeds 100-104 of the diagnosis studies only),
# on the held-out seeds 0-19, with the behaviour shifts and fixed-state detection beside them.
# Sessions of conf/budget/chosen.yaml (40 cycles x 256 episodes x 100 training steps).
# Written to results/chosen/; claims_stated_vs_chosen.md sets its claims beside table1's.
experiment: paper_chosen
role: paper
sweep: ["model=aware,unaware", "+setting=chosen", "+scenario=all,behaviour_noncooperative,behaviour_ga3c,behaviour_static", detection=true, learning=true]
seeds: {smoke: 2, quick: 3, paper: 20}
budget:
  smoke: [budget=smoke]
  quick: [budget=quick]
  paper: [budget=chosen]
folder: chosen
outputs: [runs, table1, learning, behaviour, detection, compare]
compare: {with: table1, setting: chosen, file: claims_stated_vs_chosen.md}
