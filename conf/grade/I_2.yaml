# Graded-Learning stage I.2: L = 0.1 s, fS and fD at 1/10 of nominal (8.40, 3.524).
name: I_2
L: 0.1
friction: 0.1
episodes: 2000   # the paper's budget for this stage
