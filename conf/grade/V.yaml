# Graded-Learning stage V: L = 2.0 s, fS and fD at 2/3 of nominal (8.40, 3.524).
name: V
L: 2.0
friction: 0.6666666666666666
episodes: 500   # the paper's budget for this stage
