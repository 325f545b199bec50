/* The "native" backend of qirl_torch.learner.TabularLearner: whole learners, one after another.
 *
 * The batched learner steps B learners in lockstep, one small tensor operation at a time over the
 * batch. The learners are independent, so on a CPU the same work can be done learner-major: take
 * learner b, run its own steps until it has finished (or max_steps), move to the next. Its tables
 * (58 x 4 complex64 amplitudes = 1.8 kB on the chain) stay in the L1 cache for all its steps, there
 * is no per-step dispatch, and a slow learner no longer holds 4800 batch slots for its whole run.
 *
 * This file is that loop in C, the same arithmetic as the readable path (qirl_torch/qirl.py,
 * configs.MatchedQiRL, baselines.py, value.py, schedules.py, operator.py, amplitudes.py, rng.py,
 * qirl_envs/tabular.py), written out per learner:
 *   - uniforms: the counter-based lowbias32 hash of rng.py on uint32 words (identical numbers);
 *   - float32 where the tensors are float32 (probabilities, values, returns), float64 where the
 *     readable code converts to float64 (the 2x2 algebra, schedules, sampling CDFs);
 *   - compiled with -ffp-contract=off so no multiply-add is fused behind our back.
 * Transcendentals come from libm, not from ATen's vectorised (Sleef) kernels, and float32 sums
 * may be added in another order, so it agrees with the readable path to float rounding per step
 * (tests/test_native.py: 1e-6 on the tables), not bit for bit: the same standard as "compiled".
 *
 * Entry points: qirl_native_run(job, lo, hi) runs learners [lo, hi) of the batch described by job;
 * qirl_native_amplify(...) is operator._amplify on a batch of rows. The Python side
 * (qirl_torch/backends/native.py) builds the arguments from tensors and calls them from a thread pool on
 * chunks of learners or rows.
 */

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define MAX_WRAPPERS 4
#define MAX_ACTIONS 64
#define UNBOUNDED 2147483647LL
#define ROUNDING_TOLERANCE 1e-6

enum { ALG_QIRL = 0, ALG_MATCHED = 1, ALG_TD = 2, ALG_Q = 3, ALG_JUDGED = 4 };
enum { SEL_EPSILON = 0, SEL_BOLTZMANN = 1 };
enum { SCHED_PAPER = 0, SCHED_TRUNCATED = 1 };
enum { WRAP_CAP = 0, WRAP_CLAMP = 1 };
enum { TARGET_UP = 0, TARGET_SIGNED = 1 };
/* judged.JudgedQiRL's target (in target_kind): the greedy set's, or the chosen action's */
enum { JUDGED_SET = 0, JUDGED_ACTION = 1, JUDGED_BOLTZMANN = 2 };

/* The Job struct, defined once: JOB_FIELDS(F, ARR) lists every field in order as F(type, name) or
 * ARR(type, name, length). It declares the struct and produces the exported field names, offsets
 * and sizes, which qirl_torch/backends/native.py compares with its ctypes mirror (_Job) field by field at load. */
#define JOB_FIELDS(F, ARR)                                                                                   \
    /* sizes */                                                                                              \
    F(int64_t, S) F(int64_t, A) F(int64_t, K) F(int64_t, E) F(int64_t, max_episode_steps)                    \
    /* MDP: next_state/probs/reward [S, A, K]; terminated [S, A, K]: whether each outcome ends the        \
       episode (mdp.transition_terminated()); goal [S]; action_mask [S, A]: the baselines' action sets */    \
    F(const int64_t *, next_state) F(const float *, probs) F(const float *, reward)                          \
    F(const uint8_t *, action_mask) F(const uint8_t *, terminated) F(const uint8_t *, goal)                  \
    /* algorithm */                                                                                          \
    F(int64_t, algorithm) F(int64_t, selection) F(int64_t, schedule) F(int64_t, n_wrappers)                  \
    ARR(int64_t, wrapper_kind, MAX_WRAPPERS) ARR(int64_t, wrapper_arg, MAX_WRAPPERS)                         \
    F(int64_t, phases_pi) F(int64_t, target_kind) F(int64_t, shrink) F(int64_t, max_iterations)              \
    F(int64_t, has_stop) F(double, kappa_up) F(double, kappa_down) F(double, stop_tolerance)                 \
    /* per-learner hyperparameters [B] (float64, int64) and stream keys [B] */                              \
    F(const double *, eta) F(const double *, gamma) F(const double *, k) F(const double *, phi1)             \
    F(const double *, phi2) F(const double *, epsilon) F(const double *, temperature)                        \
    F(const int64_t *, start_state) F(const int64_t *, key_action) F(const int64_t *, key_transition)        \
    F(const int64_t *, key_explore) F(const int64_t *, key_explore_action)                                   \
    /* tables: amplitudes [B, S, A, 2] float32 (re, im), values [B, S], q [B, S, A] */                       \
    F(float *, amp) F(float *, values) F(float *, q)                                                         \
    /* learner state [B] and records [B, E] */                                                               \
    F(int64_t *, obs) F(int64_t *, episode) F(int64_t *, episode_steps) F(int64_t *, converged_episode)      \
    F(float *, episode_return) F(float *, episode_max_dv) F(uint8_t *, finished) F(int64_t *, rec_steps)     \
    F(float *, rec_returns) F(uint8_t *, rec_success)                                                        \
    /* control: the lockstep counter at the start, steps to run at most (-1: until finished) */              \
    F(int64_t, counter0) F(int64_t, max_steps)                                                               \
    /* out [B]: steps each learner took, its status (0 or an ERR_ code) and the offending value */           \
    F(int64_t *, steps_taken) F(int64_t *, status) F(int64_t *, status_value)

#define JOB_DECLARE(type, name) type name;
#define JOB_DECLARE_ARRAY(type, name, n) type name[n];
typedef struct {
    JOB_FIELDS(JOB_DECLARE, JOB_DECLARE_ARRAY)
} Job;

/* Errors, reported per learner in status[b] (qirl_native_run) or returned (qirl_native_amplify);
   qirl_native_error_message(code) gives the text. A learner that fails stops before the failing
   step changes anything: its state is written back as it was before that step. */
#define NATIVE_ERRORS(X)                                                                                     \
    X(1, ERR_JOB, "invalid job sizes (S, A, K, E >= 1, A and K <= 64, 0 <= n_wrappers <= 4)")               \
    X(2, ERR_OBS, "the learner's state (obs) is outside [0, S)")                                             \
    X(3, ERR_START_STATE, "start_state is outside [0, S)")                                                   \
    X(4, ERR_EPISODE, "episode is negative")                                                                 \
    X(5, ERR_EPISODE_STEPS, "episode_steps is negative")                                                     \
    X(6, ERR_NO_ACTION, "no action has a positive probability (all-zero or NaN amplitudes or selection "     \
                        "probabilities)")                                                                    \
    X(7, ERR_ACTION, "the action is outside [0, A)")                                                         \
    X(8, ERR_ACTION_MASKED, "the sampled action is not allowed in its state (action_mask)")                  \
    X(9, ERR_NO_OUTCOME, "no outcome of the (state, action) has a positive probability (probs)")             \
    X(10, ERR_NEXT_STATE, "a next_state entry is outside [0, S)")                                            \
    X(11, ERR_ZERO_ROW, "an amplitude row has zero or non-finite norm")                                      \
    X(12, ERR_ITERATIONS, "iterations is negative")                                                       \
    X(13, ERR_PENDING, "a pending n-step transition (its count, state or action) is out of range")
#define ERROR_ENUM(code, name, text) name = code,
enum { NATIVE_OK = 0, NATIVE_ERRORS(ERROR_ENUM) };

/* ------------------------------------------------------------------ random numbers (rng.py) */
static inline uint32_t mix32(uint32_t x) {
    x ^= x >> 16;
    x *= 0x7FEB352Du;
    x ^= x >> 15;
    x *= 0x846CA68Bu;
    return x ^ (x >> 16);
}

static inline double uniform(int64_t key64, int64_t counter) {
    uint32_t key = (uint32_t)key64;
    uint32_t c = (uint32_t)counter * 0x85EBCA6Bu;
    uint32_t h = mix32(mix32(key ^ c) ^ (key << 7));
    return (double)h * (1.0 / 4294967296.0);
}

/* amplitudes.sample_categorical: inverse CDF over float64 running sums, never a zero entry;
   -1 when no entry is positive (all zero or NaN) */
static int64_t sample_categorical(const double *p, int64_t n, double u) {
    double cdf[MAX_ACTIONS];
    double run = 0.0;
    int64_t last = -1;
    for (int64_t i = 0; i < n; i++) {
        run += p[i];
        cdf[i] = run;
        if (p[i] > 0) last = i;
    }
    double threshold = u * cdf[n - 1];
    int64_t index = 0;
    for (int64_t i = 0; i < n; i++) index += cdf[i] <= threshold;
    return index < last ? index : last;
}

static inline double clampd(double x, double lo, double hi) { /* torch.clamp: NaN stays NaN */
    return x < lo ? lo : (x > hi ? hi : x);
}

static inline double safe_sqrt(double x) { return x > 0 ? sqrt(x) : 0.0; }

/* ------------------------------------------------------------------ MDP step (qirl_envs.tabular.step) */
#define UNLIKELY(x) __builtin_expect(!!(x), 0)
#define OUTSIDE(x, n) ((uint64_t)(x) >= (uint64_t)(n)) /* x < 0 or x >= n */

/* 0, or ERR_NO_OUTCOME / ERR_NEXT_STATE with the offending value in *bad (nothing read out of range);
   *terminated is the outcome's flag (terminated [S, A, K]) */
static inline int64_t mdp_step(const Job *j, int64_t s, int64_t a, double u, int64_t *next, float *reward,
                               uint8_t *terminated, int64_t *bad) {
    int64_t base = (s * j->A + a) * j->K, o = 0;
    if (j->K > 1) {
        double p[MAX_ACTIONS];
        for (int64_t i = 0; i < j->K; i++) p[i] = (double)j->probs[base + i];
        o = sample_categorical(p, j->K, u); /* same CDF rule, clamped to the last positive outcome */
        if (UNLIKELY(o < 0)) return *bad = o, ERR_NO_OUTCOME;
    }
    int64_t n = j->next_state[base + o];
    if (UNLIKELY(OUTSIDE(n, j->S))) return *bad = n, ERR_NEXT_STATE;
    *next = n;
    *reward = j->reward[base + o];
    *terminated = j->terminated[base + o];
    return NATIVE_OK;
}

/* ------------------------------------------------------------------ schedules (schedules.py) */
static int64_t optimal_grover_iterations(float prob) {
    double g = clampd((double)prob, 0.0, 1.0);
    double theta = asin(sqrt(g));
    if (!(theta > 0)) return UNBOUNDED;
    double count = floor(M_PI / (4 * theta) - 0.5 + ROUNDING_TOLERANCE);
    count = clampd(count, 0.0, (double)UNBOUNDED);
    return (int64_t)count;
}

static int64_t iterations(const Job *j, float reward, float next_value, float prob, double k) {
    double x = k * ((double)reward + (double)next_value);
    double c = j->schedule == SCHED_PAPER ? ceil(x - ROUNDING_TOLERANCE) : floor(x + ROUNDING_TOLERANCE);
    int64_t L = c > 0 ? (c < (double)UNBOUNDED ? (int64_t)c : UNBOUNDED) : 0;
    for (int64_t w = 0; w < j->n_wrappers; w++) { /* innermost first */
        int64_t cap = j->wrapper_kind[w] == WRAP_CAP ? optimal_grover_iterations(prob) : j->wrapper_arg[w];
        if (cap < L) L = cap;
    }
    return L;
}

/* ------------------------------------------------------------------ Q^L (operator.py) */
/* Q(pi, pi)^L in the (Phi_g, Phi_b) plane: real factors (f_g, f_b) with Q^L Phi = f_g Phi_g + f_b Phi_b.
 * Up to GROVER_RECURRENCE_MAX iterations by the recurrence of one application (eq. 11 at phi = pi,
 * c_g = 3 - 4g, c_b = 1 - 4g, generalised: f_g' = (1 - 2g) f_g + 2b f_b, f_b' = (1 - 2g) f_b - 2g f_g),
 * a plane rotation by 2 theta with no transcendental and no division, exact at g = 0 and g = 1;
 * above it the closed form of eq. (12) (fast.grover_scales), whose limits at g = 0, 1 it takes. */
#define GROVER_RECURRENCE_MAX 16
static void grover_scales(double g, double b, int64_t L, double *f_g, double *f_b) {
    if (L <= GROVER_RECURRENCE_MAX) {
        double c = 1 - 2 * g, x = 1.0, y = 1.0;
        for (int64_t i = 0; i < L; i++) {
            double nx = c * x + 2 * b * y;
            y = c * y - 2 * g * x;
            x = nx;
        }
        *f_g = x, *f_b = y;
        return;
    }
    double sg = sqrt(g), sb = sqrt(b), odd = 2.0 * (double)L + 1.0;
    double angle = odd * atan2(sg, sb);
    *f_g = sg > 0 ? sin(angle) / sg : odd;
    double sign = (L % 2) ? -1.0 : 1.0;
    *f_b = sb > 0 ? cos(angle) / sb : sign * odd;
}

typedef struct { double re, im; } cplx;
static inline cplx cm(cplx a, cplx b) { return (cplx){a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re}; }
static inline cplx cs(double s, cplx a) { return (cplx){s * a.re, s * a.im}; }
static inline cplx cadd(cplx a, cplx b) { return (cplx){a.re + b.re, a.im + b.im}; }
static inline cplx polar(double t) { return (cplx){cos(t), sin(t)}; }
static inline double abs_sq(cplx a) { return a.re * a.re + a.im * a.im; }

/* operator.amplification_scales for any phases: M = e^{i delta} M', M'^L = cos(Lw) I + sin(Lw)/sin(w) N. */
static void general_scales(double g, double b, int64_t Li, double phi1, double phi2, cplx *f_g, cplx *f_b) {
    cplx e1 = polar(phi1), e2 = polar(phi2);
    cplx k = {1 - e1.re, -e1.im};
    cplx rot = polar(-(phi1 + phi2) / 2);
    cplx nrot = {-rot.re, -rot.im};
    cplx m00 = cm(cm(nrot, (cplx){1 - k.re * g, -k.im * g}), e2);
    cplx m11 = cm(nrot, (cplx){1 - k.re * b, -k.im * b});
    cplx rk = cm(rot, k);
    cplx m01_bg = cs(b, rk);
    cplx m10_gb = cm(cs(g, rk), e2);
    double cos_w = 0.5 * (m00.re + m11.re);
    cplx n00 = {m00.re - cos_w, m00.im}, n11 = {m11.re - cos_w, m11.im};
    double sin_w_sq = 0.5 * (abs_sq(n00) + abs_sq(n11) + 2 * abs_sq(k) * g * b);
    double sin_w = sin_w_sq > 0 ? sqrt(sin_w_sq) : 0.0;
    double w = atan2(sin_w, cos_w), L = (double)Li;
    double ratio = sin_w > 0 ? sin(L * w) / sin_w : L * cos(L * w) / cos(w);
    cplx phase = polar(L * (phi1 + phi2) / 2);
    double cos_lw = cos(L * w);
    *f_g = cm(phase, cadd((cplx){cos_lw, 0}, cs(ratio, cadd(n00, m01_bg))));
    *f_b = cm(phase, cadd((cplx){cos_lw, 0}, cs(ratio, cadd(n11, m10_gb))));
}

/* row <- row * (good ? f_g : f_b), renormalised (float32, as operator._amplify); factors as float32 (re, im).
   A scaled row of zero or non-finite norm (an all-zero or non-finite row, or factors that vanish) is not
   written: ERR_ZERO_ROW. */
static inline int64_t scale_row(float *row, int64_t A, const uint8_t *good, float sg_re, float sg_im, float sb_re,
                                float sb_im) {
    float norm_sq = 0.0f, scaled[2 * MAX_ACTIONS];
    for (int64_t a = 0; a < A; a++) {
        float sr = good[a] ? sg_re : sb_re, si = good[a] ? sg_im : sb_im;
        float re = row[2 * a], im = row[2 * a + 1];
        float nr = re * sr - im * si, ni = re * si + im * sr;
        scaled[2 * a] = nr;
        scaled[2 * a + 1] = ni;
        norm_sq += nr * nr + ni * ni;
    }
    if (UNLIKELY(!(norm_sq > 0.0f && norm_sq <= FLT_MAX))) return ERR_ZERO_ROW;
    float inv = 1.0f / sqrtf(norm_sq);
    for (int64_t a = 0; a < 2 * A; a++) row[a] = scaled[a] * inv;
    return NATIVE_OK;
}

/* (g, b) of a good set, from float32 powers: g_raw and total summed in float32, divided in float64 */
static void good_probability(const float *power, const uint8_t *good, int64_t A, double *g, double *b) {
    float total = 0.0f, g_raw = 0.0f;
    for (int64_t a = 0; a < A; a++) {
        total += power[a];
        g_raw += good[a] ? power[a] : 0.0f;
    }
    double t = (double)total, gr = (double)g_raw, rest = t - gr;
    *g = gr / t;
    *b = (rest > 0 ? rest : 0.0) / t;
}

/* QiRL.reinforce (operator._amplify): Q(phi1, phi2)^L about the row before the update, in place */
static int64_t amplify_row(float *row, const float *power, int64_t A, int64_t action, int64_t L, int64_t phases_pi,
                           double phi1, double phi2) {
    uint8_t good[MAX_ACTIONS];
    for (int64_t a = 0; a < A; a++) good[a] = a == action;
    double g, b;
    good_probability(power, good, A, &g, &b);
    cplx f_g = {1, 0}, f_b = {1, 0}; /* L = 0: only the renormalisation, as the readable factors give exactly 1 */
    if (L == 0) {
    } else if (phases_pi) {
        double fg, fb;
        grover_scales(g, b, L, &fg, &fb);
        f_g = (cplx){fg, 0}, f_b = (cplx){fb, 0};
    } else {
        general_scales(g, b, L, phi1, phi2, &f_g, &f_b);
    }
    return scale_row(row, A, good, (float)f_g.re, (float)f_g.im, (float)f_b.re, (float)f_b.im);
}

static inline int64_t amplify_set_to(const Job *j, float *row, const float *power, const uint8_t *good, double t);

/* phase_matching._match_to on one row: the probability of the set ``good`` to t (shrinking it is
   amplifying its complement to 1 - t), good modified in place */
static int64_t match_set_to(const Job *j, float *row, const float *power, uint8_t *good, double t) {
    int64_t A = j->A;
    float total = 0.0f, in_set = 0.0f;
    for (int64_t a = 0; a < A; a++) {
        total += power[a];
        in_set += good[a] ? power[a] : 0.0f;
    }
    double gc = (double)(in_set / total);
    if (t < gc) {
        for (int64_t a = 0; a < A; a++) good[a] = !good[a];
        t = 1 - t;
    }
    return amplify_set_to(j, row, power, good, t);
}

/* configs.MatchedQiRL.reinforce (fast.matched_real): target probability, optional shrinking */
static int64_t reinforce_matched(const Job *j, float *row, const float *power, int64_t action, float reward,
                                 float next_value, float prob, double k) {
    int64_t A = j->A;
    double g0 = clampd((double)prob, 0.0, 1.0), e = (double)reward + (double)next_value, t;
    if (j->target_kind == TARGET_SIGNED && !(e >= 0)) t = g0 * (1 - clampd(-k * e, 0.0, j->kappa_down));
    else t = g0 + clampd(k * e, 0.0, j->kappa_up) * (1 - g0);
    t = clampd(t, 0.0, 1.0);
    uint8_t good[MAX_ACTIONS];
    for (int64_t a = 0; a < A; a++) good[a] = a == action;
    if (j->shrink) { /* shrinking a is amplifying its complement to 1 - t (match_set_to for one action) */
        float total = 0.0f;
        for (int64_t a = 0; a < A; a++) total += power[a];
        double gc = (double)(power[action] / total);
        if (t < gc) {
            for (int64_t a = 0; a < A; a++) good[a] = !good[a];
            t = 1 - t;
        }
    }
    return amplify_set_to(j, row, power, good, t);
}

/* baselines.selection_probabilities(..., "boltzmann") on one row: p = softmax(q / temp) over the mask
   (torch.softmax: exp(x - max) / sum; masked actions 0) */
static void boltzmann_probabilities(const float *qrow, const uint8_t *mask, int64_t A, double temp, double *p) {
    double mx = -INFINITY, sum = 0.0;
    for (int64_t a = 0; a < A; a++) {
        p[a] = mask[a] ? (double)qrow[a] / temp : -INFINITY;
        if (p[a] > mx) mx = p[a];
    }
    for (int64_t a = 0; a < A; a++) {
        p[a] = exp(p[a] - mx);
        sum += p[a];
    }
    for (int64_t a = 0; a < A; a++) p[a] /= sum;
}

/* judged.JudgedQiRL's amplification, after the Q update of (s, action), kappa in kappa_up:
   JUDGED_SET: the greedy set G of Q(s, .) over A(s) to g + kappa (T - g), T = (1 - eps) + eps |G| / |A(s)|;
   JUDGED_ACTION: the chosen action to p + kappa (T_a - p), T_a its epsilon-greedy probability
   (1 - eps) [a in G] / |G| + eps / |A(s)|;
   JUDGED_BOLTZMANN: the same with T_a = softmax(Q(s, .) / temp)_a over A(s) (as select_action's) */
static int64_t reinforce_judged(const Job *j, float *row, const float *power, const float *qrow, const uint8_t *mask,
                                int64_t action, double eps, double temp) {
    int64_t A = j->A, n_valid = 0, n_greedy = 0;
    double best = -INFINITY;
    for (int64_t a = 0; a < A; a++)
        if (mask[a] && (double)qrow[a] > best) best = (double)qrow[a];
    uint8_t good[MAX_ACTIONS];
    float total = 0.0f, in_set = 0.0f;
    for (int64_t a = 0; a < A; a++) {
        good[a] = mask[a] && (double)qrow[a] >= best;
        n_valid += mask[a];
        n_greedy += good[a];
        total += power[a];
        in_set += good[a] ? power[a] : 0.0f;
    }
    if (j->target_kind == JUDGED_ACTION || j->target_kind == JUDGED_BOLTZMANN) {
        double t_a, boltzmann[MAX_ACTIONS];
        if (j->target_kind == JUDGED_BOLTZMANN) {
            boltzmann_probabilities(qrow, mask, A, temp, boltzmann);
            t_a = boltzmann[action];
        } else {
            t_a = (good[action] ? (1 - eps) / (double)n_greedy : 0.0) + eps / (double)n_valid;
        }
        double p = (double)power[action] / (double)total;
        for (int64_t a = 0; a < A; a++) good[a] = a == action;
        return match_set_to(j, row, power, good, clampd(p + j->kappa_up * (t_a - p), 0.0, 1.0));
    }
    double target_set = (1 - eps) + eps * (double)n_greedy / (double)n_valid;
    double g = (double)in_set / (double)total;
    double t = clampd(g + j->kappa_up * (target_set - g), 0.0, 1.0);
    return match_set_to(j, row, power, good, t);
}

/* phase_matching._amplify_set_to on one row: the set ``good`` from g to t > g by Grover steps and
   one phase-matched step (nothing where g = 0 or t <= g) */
static inline int64_t amplify_set_to(const Job *j, float *row, const float *power, const uint8_t *good, double t) {
    int64_t A = j->A;
    double g, b;
    good_probability(power, good, A, &g, &b);
    if (!(g > 0 && t > g)) return NATIVE_OK;
    /* phase_matching._grover_steps: Grover iterations first where one matched step cannot reach t */
    double theta = asin(sqrt(clampd(g, 0, 1))), tau = asin(sqrt(clampd(t, 0, 1)));
    double steps = ceil((tau / (3 * theta) - 1) / 2 - 1e-12);
    steps = steps > 0 ? steps : 0;
    if (steps > (double)(j->max_iterations - 1)) steps = (double)(j->max_iterations - 1);
    double f_g = 1.0, f_b = 1.0;
    if (steps > 0) grover_scales(g, b, (int64_t)steps, &f_g, &f_b);
    double p_g = g * f_g * f_g, p_b = b * f_b * f_b;
    double g_l = p_g / (p_g + p_b), b_l = p_b / (p_g + p_b);
    double reach = g_l >= 0.25 ? 1.0 : g_l * (3 - 4 * g_l) * (3 - 4 * g_l);
    double t_l = t < reach ? t : reach;
    double s = safe_sqrt((1 - t_l) / b_l);
    double u = clampd((t_l - g_l) / (b_l * (1 + s) * 4 * g_l), 0.0, 1.0);
    double sin_phi = 2 * safe_sqrt(u * (1 - u));
    return scale_row(row, A, good, (float)(f_g * (s + 2 * u)), (float)(f_g * sin_phi), (float)(f_b * s), 0.0f);
}

/* ------------------------------------------------------------------ baselines (baselines.py) */
/* hyperparameters of learner bi, stream keys at index kb (kb = bi, or a robot of learner bi: nav_kernel.c) */
static int64_t select_action(const Job *j, int64_t bi, int64_t kb, const float *qrow, const uint8_t *mask,
                             int64_t counter) {
    int64_t A = j->A;
    double p[MAX_ACTIONS];
    if (j->selection == SEL_BOLTZMANN) {
        boltzmann_probabilities(qrow, mask, A, j->temperature[bi], p);
        return sample_categorical(p, A, uniform(j->key_explore[kb], counter));
    }
    int explore = uniform(j->key_explore[kb], counter) < j->epsilon[bi];
    double mx = -INFINITY;
    for (int64_t a = 0; a < A; a++)
        if (mask[a] && (double)qrow[a] > mx) mx = (double)qrow[a];
    for (int64_t a = 0; a < A; a++) p[a] = mask[a] && (explore || (double)qrow[a] >= mx) ? 1.0 : 0.0;
    return sample_categorical(p, A, uniform(j->key_explore_action[kb], counter));
}

/* TDControl.lookahead at one state: q(s, a) = sum_k p_k (r_k + gamma (1 - terminated_k) V(s'_k));
   ERR_NEXT_STATE with the value in *bad for a next state outside [0, S) */
static int64_t lookahead(const Job *j, const float *V, float gamma, int64_t s, float *qrow, int64_t *bad) {
    for (int64_t a = 0; a < j->A; a++) {
        float sum = 0.0f;
        for (int64_t o = 0; o < j->K; o++) {
            int64_t i = (s * j->A + a) * j->K + o, n = j->next_state[i];
            if (UNLIKELY(OUTSIDE(n, j->S))) return *bad = n, ERR_NEXT_STATE;
            float vn = j->terminated[i] ? 0.0f : V[n];
            sum += j->probs[i] * (j->reward[i] + gamma * vn);
        }
        qrow[a] = sum;
    }
    return NATIVE_OK;
}

/* ------------------------------------------------------------------ one learner step, shared */
/* The act and update halves of a learner's step, shared by run_learner (a tabular MDP) and the
   navigation path (nav_kernel.c). learner_act: the action of learner bi (hyperparameters bi, stream
   keys at index kb) in state s, with power[] = |alpha|^2 of its row (QiRL kinds); 0, or an ERR_ code
   with the value in *bad (nothing changed). */
static inline int64_t learner_act(const Job *j, int64_t bi, int64_t kb, const float *row, const float *V,
                                  const float *Q, int64_t s, int64_t counter, float *power, int64_t *action,
                                  int64_t *bad) {
    int64_t A = j->A, act;
    if (j->algorithm == ALG_QIRL || j->algorithm == ALG_MATCHED || j->algorithm == ALG_JUDGED) {
        double p[MAX_ACTIONS];
        for (int64_t a = 0; a < A; a++) {
            power[a] = row[2 * a] * row[2 * a] + row[2 * a + 1] * row[2 * a + 1];
            p[a] = (double)power[a];
        }
        act = sample_categorical(p, A, uniform(j->key_action[kb], counter));
    } else {
        float qrow[MAX_ACTIONS];
        if (j->algorithm == ALG_TD) {
            int64_t err = lookahead(j, V, (float)j->gamma[bi], s, qrow, bad);
            if (UNLIKELY(err)) return err;
        } else {
            for (int64_t a = 0; a < A; a++) qrow[a] = Q[s * A + a];
        }
        act = select_action(j, bi, kb, qrow, j->action_mask + s * A, counter);
    }
    if (UNLIKELY(OUTSIDE(act, A) || !j->action_mask[s * A + act])) {
        *bad = act;
        return act < 0 ? ERR_NO_ACTION : (act >= A ? ERR_ACTION : ERR_ACTION_MASKED);
    }
    *action = act;
    return NATIVE_OK;
}

/* learner_update: the update of learner bi's tables from (s, action, reward, next, terminated), power[]
   the row's |alpha|^2 before it, with discount gamma on the successor's value (the learner's gamma; an
   n-step update passes its return as reward and gamma^n, nav_kernel.c); *delta the TD step. 0, or
   ERR_ZERO_ROW with *bad = s and the tables as they were. */
static inline int64_t learner_update(const Job *j, int64_t bi, float *row, const float *power, float *V, float *Q,
                                     int64_t s, int64_t action, float reward, int64_t next, uint8_t terminated,
                                     float gamma, float *delta, int64_t *bad) {
    const int64_t A = j->A;
    const float eta = (float)j->eta[bi];
    int64_t err = NATIVE_OK;
    if (j->algorithm == ALG_Q || j->algorithm == ALG_JUDGED) {
        float q_next = -INFINITY;
        for (int64_t a = 0; a < A; a++)
            if (j->action_mask[next * A + a] && Q[next * A + a] > q_next) q_next = Q[next * A + a];
        if (terminated) q_next = 0.0f;
        float q_sa = Q[s * A + action];
        float td = reward + gamma * q_next - q_sa;
        *delta = eta * td;
        Q[s * A + action] = q_sa + *delta;
        if (j->algorithm == ALG_JUDGED) {
            err = reinforce_judged(j, row, power, Q + s * A, j->action_mask + s * A, action, j->epsilon[bi],
                                   j->temperature[bi]);
            if (UNLIKELY(err)) Q[s * A + action] = q_sa, *bad = s; /* the row is untouched: undo the Q step too */
        }
    } else { /* TD(0) on V (value.td0_update_) */
        float v = V[s], v_next = terminated ? 0.0f : V[next];
        float td = reward + gamma * v_next - v;
        *delta = eta * td;
        V[s] = v + *delta;
        if (j->algorithm != ALG_TD) { /* then amplify the row, with V(s') read after the TD step */
            float next_value = terminated ? 0.0f : V[next], prob = power[action];
            if (j->algorithm == ALG_QIRL)
                err = amplify_row(row, power, A, action, iterations(j, reward, next_value, prob, j->k[bi]),
                                  j->phases_pi, j->phi1[bi], j->phi2[bi]);
            else
                err = reinforce_matched(j, row, power, action, reward, next_value, prob, j->k[bi]);
            if (UNLIKELY(err)) V[s] = v, *bad = s; /* the row is untouched: undo the TD step too */
        }
    }
    return err;
}

/* ------------------------------------------------------------------ one learner */
/* Runs learner bi; returns 0, or an ERR_ code (also in status[bi], the offending value in status_value[bi]).
   Every index is checked before it is used (a few predictable branches per step): on a violation the
   learner stops before the failing step changes anything, and its state is written back. */
static int64_t run_learner(const Job *j, int64_t bi) {
    int64_t S = j->S, A = j->A, E = j->E;
    float *amp = j->amp ? j->amp + bi * S * A * 2 : 0;
    float *V = j->values ? j->values + bi * S : 0;
    float *Q = j->q ? j->q + bi * S * A : 0;
    const int64_t start = j->start_state[bi];
    int64_t obs = j->obs[bi], episode = j->episode[bi], ep_steps = j->episode_steps[bi];
    float ep_return = j->episode_return[bi], ep_max_dv = j->episode_max_dv[bi];
    int64_t converged = j->converged_episode[bi];
    uint8_t finished = j->finished[bi];
    int64_t t = 0, err = NATIVE_OK, bad = 0;
    if (!finished) {
        if (OUTSIDE(obs, S)) err = ERR_OBS, bad = obs;
        else if (OUTSIDE(start, S)) err = ERR_START_STATE, bad = start;
        else if (episode < 0) err = ERR_EPISODE, bad = episode;
        else if (ep_steps < 0) err = ERR_EPISODE_STEPS, bad = ep_steps;
        if (err) finished = 1; /* run nothing */
    }
    for (; !finished && (j->max_steps < 0 || t < j->max_steps); t++) {
        int64_t counter = j->counter0 + t, s = obs, action, next;
        float power[MAX_ACTIONS], reward, delta;
        float *row = amp ? amp + s * A * 2 : 0;
        err = learner_act(j, bi, bi, row, V, Q, s, counter, power, &action, &bad);
        if (UNLIKELY(err)) break;
        uint8_t terminated;
        err = mdp_step(j, s, action, j->K > 1 ? uniform(j->key_transition[bi], counter) : 0.0, &next, &reward,
                       &terminated, &bad);
        if (UNLIKELY(err)) break;
        err = learner_update(j, bi, row, power, V, Q, s, action, reward, next, terminated, (float)j->gamma[bi],
                             &delta, &bad);
        if (UNLIKELY(err)) break;
        /* bookkeeping (TabularLearner.step) */
        ep_steps += 1;
        ep_return += reward;
        float adv = fabsf(delta);
        if (adv > ep_max_dv || adv != adv) ep_max_dv = adv; /* torch.maximum propagates NaN */
        int ended = terminated || ep_steps >= j->max_episode_steps;
        if (ended) {
            int64_t at = bi * E + (episode < E - 1 ? episode : E - 1);
            j->rec_steps[at] = ep_steps;
            j->rec_returns[at] = ep_return;
            j->rec_success[at] = terminated && j->goal[next];
            if (j->has_stop && ep_max_dv <= j->stop_tolerance) {
                if (converged < 0) converged = episode;
                finished = 1;
            }
            episode += 1;
            if (episode >= E) finished = 1;
            obs = start;
            ep_steps = 0;
            ep_return = 0.0f;
            ep_max_dv = 0.0f;
        } else {
            obs = next;
        }
    }
    j->obs[bi] = obs;
    j->episode[bi] = episode;
    j->episode_steps[bi] = ep_steps;
    j->episode_return[bi] = ep_return;
    j->episode_max_dv[bi] = ep_max_dv;
    j->converged_episode[bi] = converged;
    j->finished[bi] = err ? j->finished[bi] : finished;
    j->steps_taken[bi] = t;
    j->status[bi] = err;
    j->status_value[bi] = bad;
    return err;
}

/* ------------------------------------------------------------------ entry points */
int64_t qirl_native_max_actions(void) { return MAX_ACTIONS; }

int64_t qirl_native_job_size(void) { return (int64_t)sizeof(Job); }

/* The layout of a struct declared by an X-macro field list (Job here, NavJob in nav_kernel.c), for
   the ctypes check: PREFIX_field_names() (comma-separated, in order), and PREFIX_offsets /
   PREFIX_field_sizes(out, n) (offsetof / sizeof of every field into out[0 .. min(n, count)),
   returning the count). LAYOUT_T names the struct where DEFINE_LAYOUT is expanded. */
#define LAYOUT_NAME(type, name) "," #name
#define LAYOUT_NAME_ARRAY(type, name, n) "," #name
#define LAYOUT_OFFSET(type, name) (int64_t)offsetof(LAYOUT_T, name),
#define LAYOUT_OFFSET_ARRAY(type, name, n) (int64_t)offsetof(LAYOUT_T, name),
#define LAYOUT_SIZE(type, name) (int64_t)sizeof(((LAYOUT_T *)0)->name),
#define LAYOUT_SIZE_ARRAY(type, name, n) (int64_t)sizeof(((LAYOUT_T *)0)->name),

static int64_t copy_layout(const int64_t *values, int64_t count, int64_t *out, int64_t n) {
    for (int64_t i = 0; i < n && i < count; i++) out[i] = values[i];
    return count;
}

#define DEFINE_LAYOUT(prefix, FIELDS)                                                                       \
    static const char prefix##_names_[] = FIELDS(LAYOUT_NAME, LAYOUT_NAME_ARRAY);                           \
    static const int64_t prefix##_offsets_[] = {FIELDS(LAYOUT_OFFSET, LAYOUT_OFFSET_ARRAY)};                \
    static const int64_t prefix##_sizes_[] = {FIELDS(LAYOUT_SIZE, LAYOUT_SIZE_ARRAY)};                      \
    const char *prefix##_field_names(void) { return prefix##_names_ + 1; }                                 \
    int64_t prefix##_offsets(int64_t *out, int64_t n) {                                                    \
        return copy_layout(prefix##_offsets_, (int64_t)(sizeof(prefix##_offsets_) / sizeof(int64_t)), out, n); \
    }                                                                                                       \
    int64_t prefix##_field_sizes(int64_t *out, int64_t n) {                                                \
        return copy_layout(prefix##_sizes_, (int64_t)(sizeof(prefix##_sizes_) / sizeof(int64_t)), out, n);     \
    }

#define LAYOUT_T Job
DEFINE_LAYOUT(qirl_native_job, JOB_FIELDS)
#undef LAYOUT_T

#define ERROR_TEXT(code, name, text) case code: return text;
/* the text of an ERR_ code ("" for 0, "unknown error" otherwise) */
const char *qirl_native_error_message(int64_t code) {
    switch (code) {
    case NATIVE_OK: return "";
    NATIVE_ERRORS(ERROR_TEXT)
    default: return "unknown error";
    }
}

#define ERROR_NAME(code, name, text) case code: return #name;
/* the name of an ERR_ code ("NATIVE_OK" for 0, "" when unknown) */
const char *qirl_native_error_name(int64_t code) {
    switch (code) {
    case NATIVE_OK: return "NATIVE_OK";
    NATIVE_ERRORS(ERROR_NAME)
    default: return "";
    }
}

/* Runs learners [lo, hi) of the batch described by job; returns how many of them failed (status[b] != 0). */
int64_t qirl_native_run(const Job *job, int64_t lo, int64_t hi) {
    int64_t failed = 0;
    if (job->S < 1 || job->A < 1 || job->A > MAX_ACTIONS || job->K < 1 || job->K > MAX_ACTIONS || job->E < 1 ||
        job->n_wrappers < 0 || job->n_wrappers > MAX_WRAPPERS) {
        for (int64_t b = lo; b < hi; b++) job->status[b] = ERR_JOB, job->status_value[b] = 0, job->steps_taken[b] = 0;
        return hi > lo ? hi - lo : 0;
    }
    for (int64_t b = lo; b < hi; b++) failed += run_learner(job, b) != NATIVE_OK;
    return failed;
}

/* operator._amplify at phi1 = phi2 = pi on rows [lo, hi), in blocks of AMP_BLOCK rows so that the
   per-row float64 work (g, b, the Grover recurrence) runs in SIMD lanes (#pragma omp simd, compiled
   with -fopenmp-simd: no OpenMP runtime). Rows with L > GROVER_RECURRENCE_MAX go through amplify_row.
   The arithmetic per row is amplify_row's (same operations, same order), so the results are equal.
   Each block's actions and iterations are checked before the block is computed. Returns 0, or an ERR_ code
   with the row in info[0] and the offending value in info[1]. */
#define AMP_BLOCK 16
static inline __attribute__((always_inline)) int64_t amplify_grover_rows(const float *rows, float *out,
                                                                         const int64_t *action, const int64_t *iters,
                                                                         const int64_t A, int64_t lo, int64_t hi,
                                                                         int64_t *info) {
    for (int64_t r0 = lo; r0 < hi; r0 += AMP_BLOCK) {
        int64_t n = hi - r0 < AMP_BLOCK ? hi - r0 : AMP_BLOCK, maxL = 0, nrest = 0, rest[AMP_BLOCK], L[AMP_BLOCK];
        float total[AMP_BLOCK], g_raw[AMP_BLOCK], norms[AMP_BLOCK];
        double g[AMP_BLOCK], b[AMP_BLOCK], x[AMP_BLOCK], y[AMP_BLOCK];
        for (int64_t i = 0; i < n; i++) {
            int64_t r = r0 + i;
            if (UNLIKELY(OUTSIDE(action[r], A))) return info[0] = r, info[1] = action[r], ERR_ACTION;
            if (UNLIKELY(iters[r] < 0)) return info[0] = r, info[1] = iters[r], ERR_ITERATIONS;
        }
#pragma omp simd
        for (int64_t i = 0; i < n; i++) {
            const float *row = rows + (r0 + i) * A * 2;
            int64_t ac = action[r0 + i];
            float t = 0.0f, p_ac = 0.0f;
            for (int64_t a = 0; a < A; a++) {
                float p = row[2 * a] * row[2 * a] + row[2 * a + 1] * row[2 * a + 1];
                t += p;
                p_ac = a == ac ? p : p_ac;
            }
            total[i] = t, g_raw[i] = p_ac;
        }
        for (int64_t i = 0; i < n; i++) {
            L[i] = iters[r0 + i];
            if (L[i] > GROVER_RECURRENCE_MAX) rest[nrest++] = r0 + i, L[i] = 0;
            if (L[i] > maxL) maxL = L[i];
        }
#pragma omp simd
        for (int64_t i = 0; i < n; i++) {
            double t = total[i], gr = g_raw[i], left = t - gr;
            g[i] = gr / t, b[i] = (left > 0 ? left : 0.0) / t, x[i] = 1.0, y[i] = 1.0;
        }
        for (int64_t k = 0; k < maxL; k++) {
#pragma omp simd
            for (int64_t i = 0; i < n; i++) { /* grover_scales' recurrence, lanes with L <= k idle */
                double c = 1 - 2 * g[i], nx = c * x[i] + 2 * b[i] * y[i], ny = c * y[i] - 2 * g[i] * x[i];
                int on = k < L[i];
                x[i] = on ? nx : x[i], y[i] = on ? ny : y[i];
            }
        }
#pragma omp simd
        for (int64_t i = 0; i < n; i++) { /* scale_row with real factors */
            const float *row = rows + (r0 + i) * A * 2;
            float *dst = out + (r0 + i) * A * 2;
            float fg = (float)x[i], fb = (float)y[i], norm_sq = 0.0f;
            int64_t ac = action[r0 + i];
            for (int64_t a = 0; a < A; a++) {
                float s = a == ac ? fg : fb, re = row[2 * a] * s - row[2 * a + 1] * 0.0f, im = row[2 * a] * 0.0f + row[2 * a + 1] * s;
                norm_sq += re * re + im * im;
            }
            norms[i] = norm_sq;
            float inv = 1.0f / sqrtf(norm_sq);
            for (int64_t a = 0; a < A; a++) {
                float s = a == ac ? fg : fb, re = row[2 * a] * s - row[2 * a + 1] * 0.0f, im = row[2 * a] * 0.0f + row[2 * a + 1] * s;
                dst[2 * a] = re * inv, dst[2 * a + 1] = im * inv;
            }
        }
        for (int64_t i = 0; i < n; i++) /* a row of zero or non-finite norm (L > 16: before the update) */
            if (!(norms[i] > 0.0f && norms[i] <= FLT_MAX)) return info[0] = r0 + i, info[1] = 0, ERR_ZERO_ROW;
        for (int64_t j = 0; j < nrest; j++) { /* large L: the closed form, row by row */
            int64_t r = rest[j];
            float power[MAX_ACTIONS], *dst = out + r * A * 2;
            for (int64_t a = 0; a < A; a++) {
                dst[2 * a] = rows[r * A * 2 + 2 * a], dst[2 * a + 1] = rows[r * A * 2 + 2 * a + 1];
                power[a] = dst[2 * a] * dst[2 * a] + dst[2 * a + 1] * dst[2 * a + 1];
            }
            if (UNLIKELY(amplify_row(dst, power, A, action[r], iters[r], 1, 0.0, 0.0)))
                return info[0] = r, info[1] = 0, ERR_ZERO_ROW;
        }
    }
    return NATIVE_OK;
}

/* operator._amplify on rows [lo, hi) of a batch: rows/out [N, A, 2] float32 (out may be rows),
   action/iterations [N] int64, phi1/phi2 [N] float64 (unused when phases_pi). Returns 0, or an ERR_ code
   with the row in info[0] and the offending value in info[1]: ERR_JOB (A outside [1, 64]), ERR_ACTION
   (outside [0, A)), ERR_ITERATIONS (< 0), ERR_ZERO_ROW (a row of zero or non-finite norm); a row is
   checked before it is read, and on an error out's rows are unspecified. */
int64_t qirl_native_amplify(const float *rows, float *out, const int64_t *action, const int64_t *iters, int64_t A,
                            int64_t phases_pi, const double *phi1, const double *phi2, int64_t lo, int64_t hi,
                            int64_t *info) {
    if (A < 1 || A > MAX_ACTIONS) return info[0] = lo, info[1] = A, ERR_JOB;
    if (phases_pi) { /* the common action counts as constants, so the inner loops unroll */
        switch (A) {
        case 2: return amplify_grover_rows(rows, out, action, iters, 2, lo, hi, info);
        case 4: return amplify_grover_rows(rows, out, action, iters, 4, lo, hi, info);
        case 8: return amplify_grover_rows(rows, out, action, iters, 8, lo, hi, info);
        default: return amplify_grover_rows(rows, out, action, iters, A, lo, hi, info);
        }
    }
    float power[MAX_ACTIONS];
    for (int64_t r = lo; r < hi; r++) {
        if (UNLIKELY(OUTSIDE(action[r], A))) return info[0] = r, info[1] = action[r], ERR_ACTION;
        if (UNLIKELY(iters[r] < 0)) return info[0] = r, info[1] = iters[r], ERR_ITERATIONS;
        const float *src = rows + r * A * 2;
        float *dst = out + r * A * 2;
        for (int64_t a = 0; a < A; a++) {
            dst[2 * a] = src[2 * a], dst[2 * a + 1] = src[2 * a + 1];
            power[a] = src[2 * a] * src[2 * a] + src[2 * a + 1] * src[2 * a + 1];
        }
        if (UNLIKELY(amplify_row(dst, power, A, action[r], iters[r], 0, phi1[r], phi2[r])))
            return info[0] = r, info[1] = 0, ERR_ZERO_ROW;
    }
    return NATIVE_OK;
}

/* ------------------------------------------------------------------ transitions into one table */
/* Applies n transitions to learner bi's tables one after another, in order, each reading the tables as
   the previous one left them (the TorchRL TabularUpdate on a shared table; qirl_torch/backends/native.py
   apply_transitions). s, a, next [n] int64, r [n] float32, term [n] uint8. Out per transition: td_error
   (r + gamma V(s') - V(s), or the Q-learning error, before the update), prob (|alpha_a|^2 before it;
   QiRL kinds) and iterations (QiRL: L; matched: 1 where the row changed). Returns 0, or an ERR_ code
   with the transition in info[0] and the offending value in info[1]; the transitions before it were
   applied, that one and the later ones not. */
int64_t qirl_native_apply(const Job *j, int64_t bi, int64_t n, const int64_t *s, const int64_t *a, const float *r,
                          const int64_t *next, const uint8_t *term, float *td_error, float *prob, int64_t *iters,
                          int64_t *info) {
    const int64_t S = j->S, A = j->A;
    if (S < 1 || A < 1 || A > MAX_ACTIONS) return info[0] = 0, info[1] = A, ERR_JOB;
    float *amp = j->amp ? j->amp + bi * S * A * 2 : 0;
    float *V = j->values ? j->values + bi * S : 0;
    float *Q = j->q ? j->q + bi * S * A : 0;
    const float gamma = (float)j->gamma[bi];
    const int q_kind = j->algorithm == ALG_Q || j->algorithm == ALG_JUDGED;
    for (int64_t i = 0; i < n; i++) {
        const int64_t si = s[i], ai = a[i], ni = next[i];
        if (UNLIKELY(OUTSIDE(si, S))) return info[0] = i, info[1] = si, ERR_OBS;
        if (UNLIKELY(OUTSIDE(ai, A))) return info[0] = i, info[1] = ai, ERR_ACTION;
        if (UNLIKELY(!j->action_mask[si * A + ai])) return info[0] = i, info[1] = ai, ERR_ACTION_MASKED;
        if (UNLIKELY(OUTSIDE(ni, S))) return info[0] = i, info[1] = ni, ERR_NEXT_STATE;
        float *row = amp ? amp + si * A * 2 : 0, power[MAX_ACTIONS], before[2 * MAX_ACTIONS], delta;
        if (row)
            for (int64_t x = 0; x < A; x++) {
                power[x] = row[2 * x] * row[2 * x] + row[2 * x + 1] * row[2 * x + 1];
                before[2 * x] = row[2 * x], before[2 * x + 1] = row[2 * x + 1];
            }
        if (q_kind) { /* baselines.q_learning_update_'s error */
            float q_next = -INFINITY;
            for (int64_t x = 0; x < A; x++)
                if (j->action_mask[ni * A + x] && Q[ni * A + x] > q_next) q_next = Q[ni * A + x];
            if (term[i]) q_next = 0.0f;
            td_error[i] = r[i] + gamma * q_next - Q[si * A + ai];
        } else { /* value.td0_update_'s error */
            td_error[i] = r[i] + gamma * (term[i] ? 0.0f : V[ni]) - V[si];
        }
        int64_t bad = 0, err = learner_update(j, bi, row, power, V, Q, si, ai, r[i], ni, term[i], (float)j->gamma[bi],
                                                  &delta, &bad);
        if (UNLIKELY(err)) return info[0] = i, info[1] = bad, err;
        prob[i] = row ? power[ai] : 0.0f;
        iters[i] = 0;
        if (j->algorithm == ALG_QIRL)
            iters[i] = iterations(j, r[i], term[i] ? 0.0f : V[ni], power[ai], j->k[bi]);
        else if (j->algorithm == ALG_MATCHED)
            for (int64_t x = 0; x < 2 * A; x++) iters[i] |= row[x] != before[x];
    }
    return NATIVE_OK;
}

/* ------------------------------------------------------------------ the navigation envs */
/* The fast env-learning path (the navigation envs fused with the learner's step) shares this file's
   learner step; it lives in its own file, compiled into the same library. */
#include "nav_kernel.c"
