# @package _global_
# The train app's side of reading=paper_text: nothing to set. The paper's reading is the schemas'
# defaults and the other groups' options (agent.actor.head=tanh, env.command_map=affine,
# env.reset=rest, reward.max_flow=200, exploration=ou, train.keep=last, env.obs_norm=true,
# env.error_integral=continuous, and the rounds schedule env.num_envs=50 agent.utd=0.25
# agent.collect_steps=10), so that today's runs stay bit for bit as they were.
{}
