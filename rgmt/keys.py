"""TensorDict keys shared by the env, the transforms and the modules.

One place for the names, so a user wiring rgmt pieces into their own code (or their own env into
rgmt's transforms and modules) can see the whole observation contract at a glance.
"""

# Written by the env (G1TrackingEnv) every step.
PROPRIO = "proprio"  # o_t [93], clean: gravity_b(3), ang_vel_b(3), q - q0 (29), qdot (29), a_{t-1} (29)
COMMAND = "command"  # g_t [38]: v_ref_b(3), w_ref_b(3), gravity_ref_b(3), q_ref(29)
PRIVILEGED = "privileged"  # o_priv [P], clean: ref base height, keypoint poses rel. root, base lin vel
REF_ROOT_ORIENTATION = "ref_root_orientation"  # [6], clean: reference root orientation in the robot root frame
MOTION_CLIP = "motion_clip"  # [] int64, index into the MotionLibrary
MOTION_FRAME = "motion_frame"  # [] int64, frame within the clip
RECOVERY = "is_recovery"  # [] bool, env started in a fall-recovery state

# Written by the transforms (rgmt.transforms).
ACTOR_PROPRIO = "actor_proprio"  # o_t [93] with observation noise, what the actor sees
PROPRIO_HISTORY = "proprio_history"  # [K+1, 93] of ACTOR_PROPRIO, oldest first, newest last
COMMAND_WINDOW = "command_window"  # [2L+1, 38] g_{t-L..t+L}, possibly with command noise
COMMAND_WINDOW_MASK = "command_window_mask"  # [2L+1] bool, False where the frame is padding
ACTOR_REF_ROOT_ORIENTATION = "actor_ref_root_orientation"  # [6] with noise; only with TransformsConfig.ref_root_orientation

# Written by the modules (rgmt.modules).
ACTION = "action"
STATE_VALUE = "state_value"
HISTORY_EMBEDDING = "history_embedding"  # h_t [n_embd]
COMMAND_EMBEDDING = "command_embedding"  # u_t [n_embd]
ATTENTION_WEIGHTS = "attention_weights"  # [heads, 2L+1]

PROPRIO_DIM = 93
COMMAND_DIM = 38
REF_ROOT_ORIENTATION_DIM = 6
NUM_ACTIONS = 29
