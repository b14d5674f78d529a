"""Array layouts shared by the numba kernels and their Python callers.

The kernels take plain arrays only (no Python objects), so the meaning of each slot is fixed
here, once: ``phys`` (the parameters), the two scalars of a chain's state, the fields of a
half-cycle record, the rows of the float and integer workspaces, and the status codes.
"""

# ---------------------------------------------------------------- phys: float64[PH_SIZE]
PH_SIN = 0        # sin(alpha): gravity along the incline (units of m g)
PH_MUS = 1        # mu_s cos(alpha): static threshold of |F|
PH_MUD = 2        # mu_d cos(alpha): dynamic friction force
PH_L0 = 3         # l0
PH_DT = 4         # Verlet time step
PH_TMAX = 5       # longest rearrangement (tau_dyn) before RearrangementError
PH_MAXREARR = 6   # most rearrangements in one half-cycle
PH_QUASI = 7      # 1.0 if mu_s == mu_d (exact quasi-static limit)
PH_SOLVER = 8     # SOLVER_* below
PH_SIZE = 9

#: Version of the exact solver's arithmetic. Within a version a seed gives the same trajectory
#: bit for bit; a new version changes only the last bits of its event times and positions (which
#: the chaotic dynamics then amplifies, ~30x per half-cycle), never the physics. 1: the solver
#: that made the shipped v0 banks (up to commit a05a565); 2: the fused stop/start search (the
#: documentation's "Solver versions").
EXACT_SOLVER_VERSION = 2
SOLVER_EXACT = 0
SOLVER_VERLET = 1
SOLVER_PLAIN = 2
SOLVER_IDS = {"exact": SOLVER_EXACT, "verlet": SOLVER_VERLET, "plain": SOLVER_PLAIN}

# ---------------------------------------------------------------- state scalars: float64[SC_SIZE]
SC_THETA = 0      # current dilation theta
SC_OFFSET = 1     # x_n = n l0 + u_n + offset (offset absorbs the creep; see driving.recentre)
SC_SIZE = 2

# ---------------------------------------------------------------- half-cycle record: float64[R_SIZE]
R_JUMP = 0        # s_g: change of the centre of mass over the half-cycle
R_XG = 1          # x_g at the end of the half-cycle
R_THETA = 2       # theta at the end (the target)
R_HEAT = 3        # |theta_end - theta_start|: heat-like cost of the temperature swing
R_WORK = 4        # mechanical work done by the driving, W = -l0 sum_i T_i dtheta
R_DISS = 5        # friction dissipation, mu_d cos(alpha) sum |dx|
R_DEL = 6         # change of elastic energy, sum_i T_i^2 / 2
R_DGRAV = 7       # change of gravitational energy, -sin(alpha) sum_n dx_n
R_NREARR = 8      # rearrangements (critical dilations reached)
R_NSTART = 9      # slider starts (rest -> sliding), the critical ones included
R_NSTOP = 10      # slider stops that stuck (sliding -> rest)
R_NREV = 11       # stops followed at once by sliding on (static friction exceeded)
R_NEVENT = 12     # R_NSTART + R_NSTOP + R_NREV
R_NSTEP = 13      # Verlet steps (0 for the exact and quasi-static solvers)
R_TSLIDE = 14     # mechanical time spent in rearrangements (tau_dyn)
R_NBUILD = 15     # exact: cluster (re)builds (eigen-projections)
R_NBUILDW = 16    # exact: sum of m^2 over the builds (their cost)
R_NROOT = 17      # exact: iterations of the stop root finder
R_SIZE = 18
RECORD_FIELDS = ("jump", "xg", "theta", "heat", "work", "dissipation", "d_elastic",
                 "d_gravity", "rearrangements", "starts", "stops", "reversals", "events",
                 "steps", "slide_time", "builds", "build_work", "root_iterations")

# ---------------------------------------------------------------- float workspace rows: float64[WF_SIZE, N]
WF_V = 0          # velocities
WF_A = 1          # accelerations (Verlet)
WF_UO = 2         # Verlet: positions at the start of the step
WF_VO = 3
WF_AO = 4
WF_P = 5          # exact: modal "position" coefficient of mode k of the cluster starting at a, at a+k
WF_VM = 6         # exact: modal velocity coefficient
WF_OM = 7         # exact: modal angular frequency
WF_M2V = 8        # exact: bound on |d^2 v_n / dt^2| of slider n
WF_M4V = 9        # exact: bound on |d^4 v_n / dt^4| of slider n
WF_TOLV = 10      # exact: velocity tolerance of slider n
WF_T0 = 11        # exact: reference time of the cluster starting at a
WF_CNT = 12       # exact: next internal event time of the cluster starting at a
WF_JT = 13        # exact: next start time of the resting slider j
WF_YD = 14        # exact: scratch, modal velocities
WF_YDD = 15       # exact: scratch, modal accelerations
WF_Y3 = 16        # exact: scratch
WF_F = 17         # Verlet: forces at the end of the step
WF_FO = 18        # Verlet: forces at the start of the step
WF_HZ = 19        # exact stop search: time up to which slider n is certified not to stop
WF_SIZE = 20

# ---------------------------------------------------------------- integer workspace rows: int64[WI_SIZE, N]
WI_ST = 0         # 0 at rest, +1 sliding down, -1 sliding up
WI_CS = 1         # Verlet: first slider of each cluster of sliding sliders
WI_CB = 2         # exact: last slider of the cluster starting at a
WI_CNS = 3        # exact: slider of the next internal event of the cluster starting at a
WI_CID = 4        # exact: first slider of the cluster of sliding slider n (-1 at rest)
WI_CE = 5         # Verlet: last slider of each cluster
WI_CNK = 6        # exact: kind of that event: EV_STOP (slider WI_CNS stops) or EV_START (it starts)
WI_MON = 7        # exact: resting neighbours whose start the cluster's search watches (1 left, 2 right)
WI_SIZE = 8
EV_STOP = 0
EV_START = 1

# ---------------------------------------------------------------- status codes
OK = 0
ERR_TIME = 1      # a rearrangement outlasted PH_TMAX
ERR_REARR = 2     # a half-cycle needed more than PH_MAXREARR rearrangements
ERR_ROOT = 3      # the event root finder did not converge
ERR_NONFINITE = 4 # a non-finite position or velocity appeared
ERR_QUASI = 5     # quasi-static limit: every slider became critical (inconsistent state)
STATUS_MESSAGES = {
    OK: "ok",
    ERR_TIME: "a rearrangement lasted longer than max_rearrangement_time",
    ERR_REARR: "a half-cycle needed more than max_rearrangements rearrangements",
    ERR_ROOT: "the event root finder did not converge",
    ERR_NONFINITE: "a non-finite position or velocity appeared",
    ERR_QUASI: "quasi-static limit: every slider became critical at once",
}
