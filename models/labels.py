"""Names of vector entries shared by the models and the runtime (pure Python, no CasADi)."""

# kinematics.workspace_margins, in order
WORKSPACE_MARGIN_NAMES = ("stroke y1 (|y1| <= l1/2)", "stroke y2 (|y2| <= l2/2)",
                          "arcsin domain of theta1 (eq. 2)", "arcsin domain of theta3 (eq. 2)",
                          "arcsin domain of theta5 (eq. 2)")

# tuning.gains margins, in order (eq. 64)
TUNING_MARGIN_NAMES = ("K_cl1 > M r2^2/(d6^2 cos th5)  (eq. 64, first)",
                       "K_cl2 > M  (eq. 64, second)",
                       "B_cl1 >= 2 sqrt(m1 (K_cl1 - m1))  (eq. 64, third)",
                       "B_cl2 >= 2 sqrt(M (K_cl2 - M))  (eq. 64, fourth)")

# the joint reference vector of the controllers (section 5, eq. 22)
REF_NAMES = ("y_d1", "v_d1", "a_d1", "j_d1", "y_d2", "v_d2", "a_d2", "j_d2",
             "K_pneud1", "dK_pneud1", "K_pneud2", "dK_pneud2")

# the plant state (models/plant.py)
STATE_NAMES = ("y1", "y2", "v1", "v2", "P_p1", "P_n1", "P_p2", "P_n2", "T_p1", "T_n1", "T_p2", "T_n2")

# divergence guard of the simulators: |y_i| beyond this many strokes stops a run
STROKE_FACTOR = 2.0
