"""Environments: the thesis's gridworld (MDP builder and gymnasium.Env)."""

from safeopt.envs.gridworld import ACTION_NAMES, DOWN, LEFT, RIGHT, STAY, UP, GridWorld, GridWorldEnv

__all__ = ["GridWorld", "GridWorldEnv", "RIGHT", "LEFT", "UP", "DOWN", "STAY", "ACTION_NAMES"]
