"""Simulated grasp benchmark on gym-aloha's bimanual ALOHA scene.

Modules (light ones import no MuJoCo, so lerobot's plugin discovery stays cheap):
    constants        rates, cameras, failure kinds, file names (light); the robot's names and
                     gripper convention are in lerobot_contactguard.robots.aloha_sim
    scene            gym-aloha physics with three cameras, shadows off, action repeat
    kinematics       IK of the right arm (our own)
    perturbations    Perturbation, presets, seeded PerturbationDistribution (light)
    scripted_policy  ScriptedPickPolicy: ACT-like chunks (chunk_size, 14) of one grasp
    outcome          labels from the simulator: OutcomeTracker, GraspMonitor (light)
    episode          EpisodeRunner: one seeded episode -> EpisodeRecord
    generate         LeRobot v3 datasets of four splits, worker processes, resumable
    report           counts per outcome / failure kind, pictures around closure
    benchmark        measure_generation_throughput
    config_robot     robot type ``contactguard_aloha_sim`` (light); robot: the Robot class
    env              env type ``contactguard_aloha`` (light); gym_env: the gym env
"""
