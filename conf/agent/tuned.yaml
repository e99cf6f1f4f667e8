# Written by the hyperparameter search (runs/multirun/tune_b1.0, 24 trials at full grade-I budget) on 2026-12-14:
# its best trial, validation IAE 379.184. Run the search again to replace it.
defaults:
- ddpg_paper
- _self_
name: tuned
lr_actor: 0.0009120923961904124
lr_critic: 0.009131052117788998
tau: 0.00048120727714348144
gamma: 0.8939948171951682
batch_size: 128
