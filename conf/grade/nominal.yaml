# the nominal plant (the same as grade VI): L = 2.5 s, fS and fD at 1 of nominal (8.40, 3.524).
name: nominal
L: 2.5
friction: 1.0
episodes: 2000   # the paper's budget for this stage
