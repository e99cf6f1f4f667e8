# G(s) = k e^{-Ls} / (1 + T s): the paper's FOPTD process (it prints "L = -2.5"; the delay is 2.5 s).
name: foptd
kind: foptd
k: 3.8163
T: 156.46
L: ${grade.L}
