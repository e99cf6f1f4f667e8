# torchrl.record.loggers.WandbLogger, offline: never touches the network (WANDB_MODE=offline).
name: wandb
kind: wandb
project: valve_torchrl
