from sb3_demaddpg.demaddpg.demaddpg import DEMADDPG
from sb3_demaddpg.demaddpg.policies import DEMADDPGPolicy, MlpPolicy

__all__ = ["DEMADDPG", "DEMADDPGPolicy", "MlpPolicy"]
