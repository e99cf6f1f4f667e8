# Graded-Learning stage II: L = 0.5 s, fS and fD at 1/5 of nominal (8.40, 3.524).
name: II
L: 0.5
friction: 0.2
episodes: 1000   # the paper's budget for this stage
