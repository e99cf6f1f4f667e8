# @package _global_
# reading=author_code: the author's released MATLAB/Simulink files (code_DDPG_Training.m,
# sm_DDPG_Training_Circuit.slx; README "Two readings of the paper" says where each item is).
# Every app composes this group and gets the valve model of the author's Stateflow function, so an
# evaluation, a stability analysis or a frontier under reading=author_code runs the valve the
# policy was trained on. The evaluation keeps the paper's experiments otherwise: its loop starts
# at rest, with no output bias. The train app's keys are in reading/train/author_code.yaml.
reading: author_code
valve:
  clip: false         # item 2: the valve function never clips the position to [0, 100]
  boundary: zero      # item 2: at exactly |u - x| = fS it returns 0 (t_xk = 0, no branch holds)
