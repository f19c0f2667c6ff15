from sb3_demaddpg.maddpg.maddpg import MADDPG
from sb3_demaddpg.maddpg.policies import MADDPGPolicy, MlpPolicy

__all__ = ["MADDPG", "MADDPGPolicy", "MlpPolicy"]
