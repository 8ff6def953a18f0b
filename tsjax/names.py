"""The names and constants every layer shares, defined once; this module imports no JAX, so
command-line parsing and result reports can use it before any array library loads."""

METHODS = ("tsmcts", "tsmcts_binary", "uniform_prior", "greedy_policy", "random")
SEARCH_METHODS = ("tsmcts", "tsmcts_binary", "uniform_prior")  # plan with the tree search
POLICY_METHODS = ("tsmcts", "tsmcts_binary", "greedy_policy")  # query the IQL policy

BASE_ENVIRONMENTS = ("coffee", "dining", "office", "bathroom")  # the dataset's codes 0..3
ENVIRONMENTS = BASE_ENVIRONMENTS + ("mixed",)  # "mixed": objects of every environment

FINAL_MOVES = ("visits", "value", "max")  # the move played from a searched tree
EXECUTORS = ("teleport", "panda", "mujoco")  # how the closed loop carries a move out

XI = 0.85  # ξ, the paper's tidiness threshold (§VI-A)
MAX_STEPS = 10  # the paper's step limit per episode (§VI-B)
