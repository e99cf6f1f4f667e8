# A trained DDPG policy (policy.pt, TorchScript) at its training sample time: controller=ddpg policy=PATH.
name: ddpg
kind: policy
path: ${policy}
dt: null     # null: the agent.dt stored in the policy file
