"""The paper's tasks by name: its seven DeepMind Control tasks (Table 1) and its four Atari games
(appendix). Names only, so that the domain registry, ``--help`` and errors can list them
without importing a simulator."""

#: The seven DeepMind Control tasks of the paper (Table 1).
PAPER_DMC_TASKS: tuple[str, ...] = (
    "cartpole_swingup",
    "cheetah_run",
    "finger_spin",
    "hopper_stand",
    "walker_stand",
    "walker_walk",
    "quadruped_run",
)

#: The paper's Atari games; any other ale-py game is ``atari/<Game>``.
PAPER_ATARI_GAMES: tuple[str, ...] = ("freeway", "boxing", "pong", "krull")
