"""Shared parts of MADDPG and DE-MADDPG."""
