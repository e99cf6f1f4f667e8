# Graded-Learning stage III: L = 1.5 s, fS and fD at 1/2 of nominal (8.40, 3.524).
name: III
L: 1.5
friction: 0.5
episodes: 1000   # the paper's budget for this stage
