# The series variant: FOPTD followed by the loop perturbation Gp(s).
name: foptd_perturbed
kind: foptd_perturbed
k: 3.8163
T: 156.46
L: ${grade.L}
