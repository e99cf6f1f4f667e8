# Graded-Learning stage IV: L = 1.5 s, fS and fD at 2/3 of nominal (8.40, 3.524).
name: IV
L: 1.5
friction: 0.6666666666666666
episodes: 1000   # the paper's budget for this stage
