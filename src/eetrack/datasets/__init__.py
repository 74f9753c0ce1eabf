"""Dataset and project adapters: HumanEva-I trials and Pose2Sim projects as sequence folders."""
