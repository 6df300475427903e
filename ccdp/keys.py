"""TensorDict keys shared by every ccdp module.

One place for every key, so that experts, composers, the policy, the failure
memory and the tasks agree without scattering string literals.
"""

# Diffusion
NOISY_ACTION = "noisy_action"  # a^k: the noisy action chunk [B, L, D] (normalized space)
TIMESTEP = "timestep"  # k: training timestep [B] (long), in [0, T-1]
EPS = "eps"  # ε: predicted noise [B, L, D]
EPS_MIX_SQNORM = "eps_mix_sqnorm"  # Σ_i γ_i ‖ε_i‖² of ε̂ = Σ_i γ_i ε_i, summed over the action dims [B]

# Environment / policy
ACTION = "action"  # executed chunk [B, p, D] (env units)
ACTION_CHUNK = "action_chunk"  # predicted chunk [B, L, D] (env units), written by the policy
CHUNK_FEATURE = "chunk_feature"  # the learned key feature z = E(chunk) of the predicted chunk [B, d_z] (policy)
OBSERVATION = "observation"  # x_t [B, d_x]
HISTORY = "history"  # h_t^H flattened [B, H * (d_a + d_x)]
REGION = "region"  # DP* region / mode label one-hot [B, R]
FAILURE = "failure"  # bool [B, 1]: the attempt that just ended failed
SUCCESS = "success"  # bool [B, 1]: the task is solved
ATTEMPT = "attempt"  # long [B, 1]: attempts made so far in this episode
EPISODE = "episode"  # long [B, 1]: the episode id of the scene's scenario (its index in its split's stream)
SUBGOALS = "subgoals"  # long [B, 1]: sub-goals reached so far in this episode (multi-goal tasks)
FINAL_STATE = "final_state"  # the state an attempt reached [B, d_f] (key feature source)
PRIMITIVE = "primitive"  # one-hot primitive label of the executed attempt [B, P]
IMPLICIT_OK = "implicit_ok"  # bool [B, 1]: this attempt respected the implicit objective
IMPLICIT_COUNTS = "implicit_counts"  # bool [B, 1]: this step's implicit_ok counts (an attempt the objective judges)
SUBGOAL_REACHED = "subgoal_reached"  # bool [B, 1]: this chunk completed one sub-goal (multi-goal tasks)
DIVERGED = "diverged"  # bool [B, 1]: the sampler met a non-finite ε or x̂0 in some step of this chunk
CLIPPED_STEPS = "clipped_steps"  # long [B, 1]: denoising steps of this chunk where the x̂0 clamp changed x̂0
EVALUATIONS = "denoiser_evaluations"  # long [B, 1]: composed-ε̂ evaluations this chunk cost its scene (sampling
#   steps × corrector particles and moves × candidates, and the candidates' ranking)

# Failure memory
FAILURES = "failures"
FAILURE_FEATURES = (FAILURES, "features")  # z_i [B, N_max, d_z]
FAILURE_MASK = (FAILURES, "mask")  # bool [B, N_max]
FAILURE_CONDITION = "failure_feature"  # z^f bound to a recovery expert's `failure` condition [B, d_z]

# Condition names a recipe may use, and the key each one reads.
CONDITION_KEYS = {
    "observation": OBSERVATION,
    "history": HISTORY,
    "region": REGION,
    "failure": FAILURE_CONDITION,
    "failure_set": FAILURE_FEATURES,  # the whole memory, for a set-conditioned recovery expert [B, N_max, d_z]
    "failure_set_mask": FAILURE_MASK,  # ... and which of its slots hold a failure [B, N_max]
}
SCENARIO = "scenario"  # nested: an episode's hidden parameters (demonstrations; results JSON "scenarios")
MODE = "mode"  # long [B]: the demonstrator's mode label (goal, mechanism, primitive)
