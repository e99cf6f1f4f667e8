"""TorchRL environment of the valve loop and its transforms."""

from valve_torchrl.envs.valve_env import WEAR_KEYS, ValveEnv, action_to_command, command_to_action

__all__ = ["WEAR_KEYS", "ValveEnv", "action_to_command", "command_to_action"]
