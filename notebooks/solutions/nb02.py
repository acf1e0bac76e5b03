"""Solutions, notebook 02."""
D_C, D_V, V_TH, A = 0.5, 0.75, 0.5, 0.5


def pseudo_gradient(v):
    return ((v - V_TH).abs() < A).to(v.dtype)  # supplementary eq. 7, an open window


def bptt_step(g_o, v, o, g_v_next, g_c_next):
    g_v = pseudo_gradient(v) * g_o + D_V * (1 - o) * g_v_next  # the BPTT recursion, supplementary eq. 9
    g_c = g_v + D_C * g_c_next  # corrected: c_t enters v_t
    return g_v, g_c
