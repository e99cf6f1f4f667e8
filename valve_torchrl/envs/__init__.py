"""TorchRL environment of the valve loop and its transforms."""

from valve_torchrl.envs.commands import COMMAND_MAPS, check_action_map
from valve_torchrl.envs.valve_env import (
    ENV_RESETS,
    ERROR_INTEGRALS,
    WEAR_KEYS,
    ValveEnv,
    action_to_command,
    command_to_action,
)

__all__ = ["COMMAND_MAPS", "ENV_RESETS", "ERROR_INTEGRALS", "WEAR_KEYS", "ValveEnv", "action_to_command",
           "check_action_map", "command_to_action"]
