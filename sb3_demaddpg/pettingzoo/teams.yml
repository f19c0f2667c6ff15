# The teams of every MPE2 scenario, for the joint view (sb3_demaddpg.teams). Agents of one team cooperate on the
# team's reward; teams play against each other. A member is an agent name or a shell-style pattern ("adversary_*",
# for any number of them); every agent of the scenario must be in exactly one team. Names, not id prefixes, decide:
# in simple_crypto alice_0 and bob_0 play against eve_0, and in simple_world_comm leadadversary_0 leads the
# adversaries.
simple_v3:
  agents: [agent_0]
simple_spread_v4:
  agents: ["agent_*"]
simple_reference_v3:
  agents: ["agent_*"]
simple_formation_v2:
  agents: ["agent_*"]
simple_line_v2:
  agents: ["agent_*"]
simple_speaker_listener_v4:
  team: [speaker_0, listener_0]
simple_adversary_v3:
  adversaries: ["adversary_*"]
  agents: ["agent_*"]
simple_tag_v4:
  adversaries: ["adversary_*"]
  agents: ["agent_*"]
simple_push_v3:
  adversaries: ["adversary_*"]
  agents: ["agent_*"]
simple_crypto_v3:
  speakers: [alice_0, bob_0]
  eavesdropper: [eve_0]
simple_world_comm_v3:
  adversaries: [leadadversary_0, "adversary_*"]
  agents: ["agent_*"]
collect_treasure_v1:
  agents: ["collector_*", "deposit_*"]
