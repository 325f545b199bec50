/* The navigation envs in C, fused with the learners' step: the fast env-learning path
 * (qirl_torch/nav_runner.py, binding in qirl_torch/backends/nav.py).
 *
 * native_kernel.c #includes this file at its end, so it shares the learners' step (learner_act,
 * learner_update), the random numbers and the error codes; the two are one library.
 *
 * One call of qirl_nav_step advances learners [lo, hi) by one lockstep step, as one
 * qirl_torch.env_runner.EnvRunner.step does, with the env dynamics written out per robot:
 *   - the grid world of envs/grid_world.py (GridWorld.step: the swept path, the collision, the
 *     goal disc; ranges by one gather from the range tables of envs/sensors.py);
 *   - the office corridor of envs/corridor.py (Corridor.step: differential drive, collision
 *     substeps, rays against wall segments, the ultrasonic/infrared models and their fusion);
 *   - the discretiser of envs/discretize.py (RangeDiscretizer: sector minima, range bins, goal
 *     bearing bin, goal-distance bin, mixed-radix index).
 * Learner l owns robots l R .. l R + R - 1 (R robots per learner, one table). Within a step all R
 * robots first choose their actions from the table as it is at the start of the step; then robot 0,
 * 1, ..., R - 1 in that order moves and updates the table, each update reading the table as the
 * previous robot's update left it. At R = 1 this is EnvRunner's step.
 *
 * The env's randomness is not drawn here: resets (start and goal cells, start jitter) and sensor
 * noise are drawn by the Python side from the env's own torch.Generator, in the order the torch
 * envs draw them, and passed in (reset_u64, reset_u32, noise, odom_noise).
 *
 * Arithmetic: integer arithmetic is exact (the grid world is all integers but the bearing);
 * float32 where the torch envs use float32, operation by operation (compiled with
 * -ffp-contract=off). The transcendentals (sin, cos, atan2) are libm's, not ATen's vectorised
 * ones, which round differently in about 5 % of float32 arguments (by one ulp): the corridor's poses
 * and ranges and the goal bearing agree with the torch envs to float rounding, and a discretised
 * state can differ where a value lies within an ulp of a bin edge (rare; tests/test_fast_env_path.py).
 * The shaping term (GridParams / CorridorParams.shaping, envs/shaping.py) takes libm's correctly
 * rounded sqrtf of the squared goal distances; ATen's float32 sqrt is not always correctly rounded,
 * so shaped rewards agree with the torch envs to about 1e-5, not bit for bit.
 */

#define NAV_MAX_SENSORS 64
#define NAV_MAX_PATH 64
#define NAV_MAX_SUBSTEPS 64
#define NAV_MAX_N_STEP 256

enum { NAV_GRID = 0, NAV_CORRIDOR = 1 };
enum { TASK_NAVIGATION = 0, TASK_WANDER = 1 };

/* The NavJob struct, defined once, as Job (native_kernel.c): qirl_torch/backends/nav.py's _NavJob
   is checked against these names, offsets and sizes at load. Scalars that the torch envs hold as
   Python floats are doubles here and rounded to float32 where torch rounds them. */
#define NAV_FIELDS(F, ARR)                                                                                   \
    /* robots B = L R, robots per learner R, records per learner E, env kind (NAV_GRID, NAV_CORRIDOR) */     \
    F(int64_t, B) F(int64_t, R) F(int64_t, E) F(int64_t, env)                                                \
    /* discretiser: N ranges; members [n_sectors, N]; edges [n_edges] float32; radix [n_sectors];            \
       G bearing sectors (0: none); range_states = K^n_sectors; goal-distance edges [n_dist_edges] float32  \
       (0: no distance bins); move_bins (1: none; A + 1: the grid robot's previous move + 1); nearest_bins \
       (1: none; 2: the grid robot nearer the goal than ever before in its episode, GridParams.nearest_flag) */ \
    F(int64_t, n_ranges) F(int64_t, n_sectors) F(const uint8_t *, members) F(int64_t, n_edges)               \
    F(const float *, edges) F(const int64_t *, radix) F(int64_t, bearing_sectors) F(int64_t, range_states)   \
    F(int64_t, n_dist_edges) F(const float *, dist_edges) F(int64_t, move_bins) F(int64_t, nearest_bins)     \
    /* rewards, time limit; potential-based shaping c, gamma_s (Grid/CorridorParams.shaping; 0: none) */  \
    F(int64_t, max_steps) F(double, step_reward) F(double, goal_reward) F(double, collision_reward)           \
    F(double, survive_reward) F(double, shaping) F(double, shaping_gamma)                                    \
    /* grid: task, maps [M, H, W] (cspace uint8), range tables [M, H, W, N] float32 (sensors last), paths   \
       [8, n_path, 2], free cells [M, n_free] (flat y W + x) and their counts [M] */                          \
    F(int64_t, task) F(int64_t, M) F(int64_t, H) F(int64_t, W) F(int64_t, n_path) F(int64_t, n_free)            \
    F(const uint8_t *, cspace) F(const float *, range_table) F(const int64_t *, paths)                       \
    F(const int64_t *, free_cells) F(const int64_t *, free_counts) F(double, goal_radius_sq)                 \
    F(double, min_goal_distance)                                                                             \
    /* a fixed start / goal cell [2] of every episode (GridParams.start, .goal), or none */                 \
    F(const int64_t *, fixed_start) F(const int64_t *, fixed_goal)                                           \
    /* grid state: xy [B, 2], goal [B, 2], map_id [B]; with nearest_bins 2 the episode's smallest squared   \
       goal distance best_d2 [B] and the nearest flag [B] (GridState.best_d2, .nearest), else none */        \
    F(int64_t *, xy) F(int64_t *, goal) F(const int64_t *, map_id) F(int64_t *, best_d2) F(uint8_t *, nearest) \
    /* corridor: segments [n_seg, 5] float32 (ax, ay, ex, ey, 1 / |e|^2), commands [A, 2], P sensor angles,  \
       n_sub collision substeps, target room bounds shrunk by the radius [4] (x0, x1, y0, y1), goal [2],   \
       start pose [3], start jitter [3], sensor models (min, max, sigma_abs, sigma_rel, dropout) */          \
    F(int64_t, n_seg) F(const float *, seg) F(const float *, commands) F(int64_t, P)                         \
    F(const float *, sensor_angles) F(int64_t, n_sub) F(double, dt) F(double, robot_radius)                  \
    F(double, wheel_base) F(double, odometry_noise) F(const float *, target) F(const float *, goal_xy)        \
    F(const float *, start_pose) F(const float *, start_jitter) ARR(double, ultrasonic, 5)                  \
    ARR(double, infrared, 5)                                                                                 \
    /* corridor state: pose [B, 3], odom [B, 3] float32 */                                                   \
    F(float *, pose) F(float *, odom)                                                                        \
    /* both: steps into the episode [B] */                                                                   \
    F(int64_t *, t)                                                                                          \
    /* randomness drawn by the caller: grid reset [B, 17] float64; corridor reset jitter [B, 3] float32,     \
       sensor noise [4, B, P] float32 (ultrasonic normal, uniform, infrared normal, uniform), odometry       \
       noise [B, 2] float32 (or none) */                                                                     \
    F(const double *, reset_u64) F(const float *, reset_u32) F(const float *, noise)                         \
    F(const float *, odom_noise)                                                                             \
    /* per robot: state index [B], out: next state index, action, reward, terminated, truncated [B];         \
       episode steps, return */                                                                              \
    F(int64_t *, state) F(int64_t *, next_state) F(int64_t *, action) F(float *, reward)                     \
    F(uint8_t *, terminated)                                                                                 \
    F(uint8_t *, truncated) F(int64_t *, episode_steps) F(float *, episode_return)                           \
    /* per learner: episodes done [L], finished [L], records [L, E] */                                       \
    F(int64_t *, episode) F(uint8_t *, finished) F(int64_t *, rec_steps) F(float *, rec_returns)             \
    F(uint8_t *, rec_success) F(uint8_t *, rec_terminated)                                                   \
    /* n-step returns (nav_pending_update): n_step (1: one-step updates, the rest unused); per robot its     \
       pending transitions of this episode, oldest first: states, actions [B, n_step], rewards [B, n_step]  \
       float32, and their count [B] (in [0, n_step) between steps) */                                        \
    F(int64_t, n_step) F(int64_t *, pending_state) F(int64_t *, pending_action) F(float *, pending_reward)    \
    F(int64_t *, pending_count)                                                                              \
    /* the lockstep counter; out per learner: status (0 or an ERR_ code) and the offending value */          \
    F(int64_t, counter) F(int64_t *, status) F(int64_t *, status_value)

typedef struct {
    NAV_FIELDS(JOB_DECLARE, JOB_DECLARE_ARRAY)
} NavJob;

/* ------------------------------------------------------------------ discretiser (envs/discretize.py) */
/* torch.bucketize(x, edges, right=True) for one value: #{edges <= x}, NaN in the last bin */
static inline int64_t nav_bucket(const float *edges, int64_t n, float x) {
    int64_t bin = 0;
    for (int64_t e = 0; e < n; e++) bin += !(x < edges[e]);
    return bin;
}

/* RangeDiscretizer.__call__ on one observation: ranges [n_ranges], the goal bearing's (cos b, sin b),
   the goal distance, the previous move (-1: none) and the nearest flag (0 or 1) */
static int64_t nav_discretise(const NavJob *nv, const float *ranges, float cos_b, float sin_b, float dist,
                              int64_t move, int64_t nearest) {
    int64_t index = 0, N = nv->n_ranges;
    for (int64_t j = 0; j < nv->n_sectors; j++) {
        float mn = INFINITY; /* masked_fill(inf).amin: NaN propagates */
        for (int64_t i = 0; i < N; i++)
            if (nv->members[j * N + i] && (ranges[i] < mn || ranges[i] != ranges[i])) mn = ranges[i];
        index += nav_bucket(nv->edges, nv->n_edges, mn) * nv->radix[j];
    }
    const int64_t G = nv->bearing_sectors;
    if (G) {
        double b = (double)atan2f(sin_b, cos_b);
        int64_t g = (int64_t)floor((b + M_PI / (double)G) / (2 * M_PI / (double)G));
        g %= G;
        index += nv->range_states * (g < 0 ? g + G : g);
    }
    if (nv->n_dist_edges)
        index += nv->range_states * (G ? G : 1) * nav_bucket(nv->dist_edges, nv->n_dist_edges, dist);
    if (nv->move_bins > 1) { /* RangeDiscretizer.move_bin: move + 1, clamped */
        int64_t m = move + 1;
        m = m < 0 ? 0 : (m > nv->move_bins - 1 ? nv->move_bins - 1 : m);
        index += nv->range_states * (G ? G : 1) * (nv->n_dist_edges + 1) * m;
    }
    if (nv->nearest_bins > 1) /* RangeDiscretizer.nearest_bin: 1 for a set flag */
        index += nv->range_states * (G ? G : 1) * (nv->n_dist_edges + 1) * nv->move_bins * (nearest != 0);
    return index;
}

/* ------------------------------------------------------------------ grid world (envs/grid_world.py) */
static int64_t grid_observe(const NavJob *nv, int64_t b, int64_t move) {
    const int64_t m = nv->map_id[b], x = nv->xy[2 * b], y = nv->xy[2 * b + 1], H = nv->H, W = nv->W;
    float ranges[NAV_MAX_SENSORS], cos_b = 1.0f, sin_b = 0.0f, dist = 0.0f;
    const float *cell = nv->range_table + ((m * H + y) * W + x) * nv->n_ranges; /* one cache line per cell */
    for (int64_t i = 0; i < nv->n_ranges; i++) ranges[i] = cell[i];
    if (nv->bearing_sectors) { /* GridWorld.observe: bearing = atan2 of (goal - xy) in float32 */
        float dx = (float)(nv->goal[2 * b] - x), dy = (float)(nv->goal[2 * b + 1] - y);
        float bearing = atan2f(dy, dx);
        cos_b = cosf(bearing), sin_b = sinf(bearing);
        dist = sqrtf(dx * dx + dy * dy); /* exact: integer squares below 2^24 */
    }
    return nav_discretise(nv, ranges, cos_b, sin_b, dist, move, nv->nearest ? nv->nearest[b] : 0);
}

/* GridWorld.step for robot b without the observation (grid_observe) */
static void grid_move(const NavJob *nv, int64_t b, int64_t a, float *reward, uint8_t *term, uint8_t *trunc) {
    const int64_t W = nv->W, H = nv->H, n = nv->n_path, m = nv->map_id[b];
    const int64_t x0 = nv->xy[2 * b], y0 = nv->xy[2 * b + 1], *path = nv->paths + a * n * 2;
    int64_t first = n - 1, collided = 0;
    for (int64_t k = 0; k < n; k++) {
        int64_t px = x0 + path[2 * k], py = y0 + path[2 * k + 1];
        if (px < 0 || px >= W || py < 0 || py >= H || nv->cspace[(m * H + py) * W + px]) {
            collided = 1, first = k;
            break;
        }
    }
    int64_t ex = x0 + path[2 * first], ey = y0 + path[2 * first + 1];
    ex = ex < 0 ? 0 : (ex > W - 1 ? W - 1 : ex);
    ey = ey < 0 ? 0 : (ey > H - 1 ? H - 1 : ey);
    nv->xy[2 * b] = ex, nv->xy[2 * b + 1] = ey;
    int64_t t = ++nv->t[b], reached = 0;
    if (nv->task == TASK_NAVIGATION) {
        int64_t dx = ex - nv->goal[2 * b], dy = ey - nv->goal[2 * b + 1];
        reached = !collided && (float)(dx * dx + dy * dy) <= (float)nv->goal_radius_sq; /* compared in float32 */
        if (nv->best_d2) { /* GridWorld.step: nearer than every earlier cell of the episode */
            int64_t d2 = dx * dx + dy * dy;
            nv->nearest[b] = d2 < nv->best_d2[b];
            if (d2 < nv->best_d2[b]) nv->best_d2[b] = d2;
        }
        *reward = (float)(collided ? nv->collision_reward : (reached ? nv->goal_reward : nv->step_reward));
        if (nv->shaping != 0.0) { /* F = c (d - gamma_s d') in float32, as GridWorld.step */
            int64_t ox = x0 - nv->goal[2 * b], oy = y0 - nv->goal[2 * b + 1];
            float d_old = sqrtf((float)(ox * ox + oy * oy)), d_new = sqrtf((float)(dx * dx + dy * dy));
            *reward = *reward + (float)nv->shaping * (d_old - (float)nv->shaping_gamma * d_new);
        }
    } else {
        *reward = (float)(collided ? nv->collision_reward : nv->survive_reward);
    }
    *term = collided || reached;
    *trunc = !*term && t >= nv->max_steps;
}

/* GridWorld.reset of the nearest flag: the start is the nearest cell so far */
static inline void grid_reset_nearest(const NavJob *nv, int64_t b) {
    if (!nv->best_d2) return;
    int64_t dx = nv->xy[2 * b] - nv->goal[2 * b], dy = nv->xy[2 * b + 1] - nv->goal[2 * b + 1];
    nv->best_d2[b] = dx * dx + dy * dy, nv->nearest[b] = 1;
}

/* GridWorld._sample_free with uniform u on map m: (x, y) */
static inline void grid_sample_free(const NavJob *nv, int64_t m, double u, int64_t *x, int64_t *y) {
    int64_t count = nv->free_counts[m], k = (int64_t)(u * (double)count);
    k = k > count - 1 ? count - 1 : k;
    int64_t flat = nv->free_cells[m * nv->n_free + k];
    *x = flat % nv->W, *y = flat / nv->W;
}

/* GridWorld.reset of robot b from its 17 uniforms: start, then the first of 16 goal candidates at least
   min_goal_distance away (else the farthest, the first on ties). The wander task has no goal (nothing
   reads it): there the goal is not sampled and stays as it was. */
static int64_t grid_reset(const NavJob *nv, int64_t b) {
    const double *u = nv->reset_u64 + 17 * b;
    const int64_t m = nv->map_id[b];
    int64_t sx, sy, pick = -1, far = 0, cx[16], cy[16];
    double far_d = -INFINITY;
    if (nv->fixed_start)
        sx = nv->fixed_start[0], sy = nv->fixed_start[1];
    else
        grid_sample_free(nv, m, u[0], &sx, &sy);
    nv->xy[2 * b] = sx, nv->xy[2 * b + 1] = sy;
    nv->t[b] = 0;
    if (nv->task == TASK_WANDER) return grid_observe(nv, b, -1);
    if (nv->fixed_goal) {
        nv->goal[2 * b] = nv->fixed_goal[0], nv->goal[2 * b + 1] = nv->fixed_goal[1];
        grid_reset_nearest(nv, b);
        return grid_observe(nv, b, -1);
    }
    for (int64_t c = 0; c < 16; c++) {
        grid_sample_free(nv, m, u[1 + c], &cx[c], &cy[c]);
        double dx = (double)(cx[c] - sx), dy = (double)(cy[c] - sy), d = sqrt(dx * dx + dy * dy);
        if (pick < 0 && d >= nv->min_goal_distance) pick = c;
        if (d > far_d) far_d = d, far = c;
    }
    pick = pick < 0 ? far : pick;
    nv->goal[2 * b] = cx[pick], nv->goal[2 * b + 1] = cy[pick];
    grid_reset_nearest(nv, b);
    return grid_observe(nv, b, -1);
}

/* ------------------------------------------------------------------ corridor (envs/corridor.py) */
static inline float torch_sinc(float x) { /* torch.sinc: sin(pi x) / (pi x), 1 at 0 */
    if (x == 0.0f) return 1.0f;
    float p = (float)M_PI * x;
    return sinf(p) / p;
}

/* corridor.diff_drive_step: pose [3] -> out [3] */
static inline void diff_drive(const float *pose, float v, float om, float dt, float *out) {
    float half = om * (dt / 2.0f);
    float chord = v * dt * torch_sinc(half / (float)M_PI);
    float heading = pose[2] + half, theta = pose[2] + om * dt;
    theta = atan2f(sinf(theta), cosf(theta));
    out[0] = pose[0] + chord * cosf(heading);
    out[1] = pose[1] + chord * sinf(heading);
    out[2] = theta;
}

/* Corridor.collides: distance to the nearest wall (sensors.point_segment_distance) < robot_radius */
static inline int corridor_collides(const NavJob *nv, float x, float y) {
    float best = INFINITY;
    for (int64_t s = 0; s < nv->n_seg; s++) {
        const float *g = nv->seg + 5 * s;
        float apx = x - g[0], apy = y - g[1];
        float u = (apx * g[2] + apy * g[3]) * g[4];
        u = u < 0.0f ? 0.0f : (u > 1.0f ? 1.0f : u);
        float qx = apx - u * g[2], qy = apy - u * g[3], d2 = qx * qx + qy * qy;
        if (d2 < best || d2 != d2) best = d2;
    }
    return sqrtf(best) < (float)nv->robot_radius;
}

/* sensors.ray_segment_distance for one ray */
static inline float corridor_ray(const NavJob *nv, float px, float py, float dx, float dy) {
    float best = INFINITY;
    for (int64_t s = 0; s < nv->n_seg; s++) {
        const float *g = nv->seg + 5 * s;
        float denom = dx * g[3] - dy * g[2], apx = g[0] - px, apy = g[1] - py;
        float t = (apx * g[3] - apy * g[2]) / denom, u = (apx * dy - apy * dx) / denom;
        if (fabsf(denom) > 1e-12f && t >= 0.0f && u >= 0.0f && u <= 1.0f && t < best) best = t;
    }
    return best;
}

/* sensors.RangeSensorModel.__call__ with its normal and uniform draws */
static inline float range_sensor(const double *model, float d, float normal, float uniform01) {
    float lo = (float)model[0], hi = (float)model[1];
    float dc = d < lo ? lo : d; /* clamp_min (NaN stays NaN) */
    float r = dc + ((float)model[2] + (float)model[3] * dc) * normal;
    r = r < lo ? lo : (r > hi ? hi : r);
    return (d > hi || uniform01 < (float)model[4]) ? hi : r;
}

/* Corridor.observe of robot b with the noise of this call, discretised */
static int64_t corridor_observe(const NavJob *nv, int64_t b) {
    const float *pose = nv->pose + 3 * b, *odom = nv->odom + 3 * b, radius = (float)nv->robot_radius;
    const int64_t P = nv->P, B = nv->B;
    float fused[NAV_MAX_SENSORS];
    for (int64_t i = 0; i < P; i++) {
        float ang = pose[2] + nv->sensor_angles[i], dx = cosf(ang), dy = sinf(ang);
        float d = corridor_ray(nv, pose[0] + radius * dx, pose[1] + radius * dy, dx, dy);
        float us = range_sensor(nv->ultrasonic, d, nv->noise[(0 * B + b) * P + i], nv->noise[(1 * B + b) * P + i]);
        float ir = range_sensor(nv->infrared, d, nv->noise[(2 * B + b) * P + i], nv->noise[(3 * B + b) * P + i]);
        fused[i] = ir < (float)nv->infrared[1] ? ir : us; /* sensors.fuse_pair */
    }
    float gx = nv->goal_xy[0] - odom[0], gy = nv->goal_xy[1] - odom[1];
    float bearing = atan2f(gy, gx) - odom[2];
    return nav_discretise(nv, fused, cosf(bearing), sinf(bearing), sqrtf(gx * gx + gy * gy), -1, 0);
}

/* Corridor.step for robot b; returns the next state index */
static int64_t corridor_step(const NavJob *nv, int64_t b, int64_t a, float *reward, uint8_t *term, uint8_t *trunc) {
    float *pose = nv->pose + 3 * b, *odom = nv->odom + 3 * b, poses[NAV_MAX_SUBSTEPS][3];
    const float v = nv->commands[2 * a], om = nv->commands[2 * a + 1], dt = (float)nv->dt;
    const int64_t n = nv->n_sub;
    int64_t idx = n - 1, collided = 0;
    for (int64_t k = 0; k < n; k++) {
        diff_drive(pose, v, om, dt * ((float)(k + 1) / (float)n), poses[k]);
        if (!collided && corridor_collides(nv, poses[k][0], poses[k][1])) collided = 1, idx = k;
    }
    float vo = v, omo = om;
    if (nv->odometry_noise > 0) { /* twist_to_wheels, noisy encoders, wheels_to_twist */
        float wb = (float)nv->wheel_base, noise = (float)nv->odometry_noise;
        float left = v - om * wb / 2.0f, right = v + om * wb / 2.0f;
        left = left * (1.0f + noise * nv->odom_noise[2 * b]);
        right = right * (1.0f + noise * nv->odom_noise[2 * b + 1]);
        vo = (left + right) / 2.0f, omo = (right - left) / wb;
    }
    float new_odom[3];
    const float old_x = pose[0], old_y = pose[1];
    diff_drive(odom, vo, omo, dt * (float)(idx + 1) / (float)n, new_odom);
    for (int i = 0; i < 3; i++) pose[i] = poses[idx][i], odom[i] = new_odom[i];
    int64_t t = ++nv->t[b];
    const float *tg = nv->target; /* in_target: the whole disc inside the target room */
    int64_t reached = !collided && pose[0] >= tg[0] && pose[0] <= tg[1] && pose[1] >= tg[2] && pose[1] <= tg[3];
    *reward = (float)(collided ? nv->collision_reward : (reached ? nv->goal_reward : nv->step_reward));
    if (nv->shaping != 0.0) { /* F = c (d - gamma_s d'), d the true distance to the room's centre, as Corridor.step */
        float ox = nv->goal_xy[0] - old_x, oy = nv->goal_xy[1] - old_y;
        float nx = nv->goal_xy[0] - pose[0], ny = nv->goal_xy[1] - pose[1];
        float d_old = sqrtf(ox * ox + oy * oy), d_new = sqrtf(nx * nx + ny * ny);
        *reward = *reward + (float)nv->shaping * (d_old - (float)nv->shaping_gamma * d_new);
    }
    *term = collided || reached;
    *trunc = !*term && t >= nv->max_steps;
    return corridor_observe(nv, b);
}

/* Corridor.reset of robot b: the start pose plus jitter, odometry at the true pose */
static int64_t corridor_reset(const NavJob *nv, int64_t b) {
    float *pose = nv->pose + 3 * b, *odom = nv->odom + 3 * b;
    for (int i = 0; i < 3; i++) {
        float u = nv->reset_u32[3 * b + i] * 2.0f - 1.0f;
        pose[i] = odom[i] = nv->start_pose[i] + u * nv->start_jitter[i];
    }
    nv->t[b] = 0;
    return corridor_observe(nv, b);
}

/* ------------------------------------------------------------------ one lockstep step */
/* A step of learners [lo, hi) runs in blocks of about NAV_BLOCK robots, in three passes over a block:
   act (every robot), move (every robot: the env step and the next state index), update (learner by
   learner, robot 0 first). Learners are independent and each learner's robots all act before any of its
   updates, so this is the order of the module header; the passes let the next robots' table rows and
   range cells be prefetched (NAV_PREFETCH robots ahead) while the current ones are computed. */
#define NAV_BLOCK 256
#define NAV_PREFETCH 8

static inline float *table_row(const Job *j, float *base, int64_t l, int64_t s, int64_t width) {
    return base ? base + (l * j->S + s) * width : 0;
}

static inline void prefetch_row(const Job *j, const NavJob *nv, int64_t b, int next_state) {
    int64_t l = b / nv->R, s = next_state ? nv->next_state[b] : nv->state[b];
    if (OUTSIDE(s, j->S)) return;
    if (j->amp) {
        const float *row = table_row(j, j->amp, l, s, j->A * 2);
        __builtin_prefetch(row), __builtin_prefetch(row + 2 * j->A - 1);
    }
    if (j->q) __builtin_prefetch(table_row(j, j->q, l, s, j->A));
    if (j->values) __builtin_prefetch(j->values + l * j->S + s);
}

/* the act pass: robots [b0, b1); 0, or the first failing learner's error (its status set) */
static int64_t nav_act(const Job *j, const NavJob *nv, int64_t b0, int64_t b1) {
    const int64_t S = j->S, A = j->A;
    float power[MAX_ACTIONS];
    int64_t err = NATIVE_OK;
    for (int64_t b = b0; b < b1; b++) {
        if (b + NAV_PREFETCH < b1) prefetch_row(j, nv, b + NAV_PREFETCH, 0);
        int64_t l = b / nv->R, s = nv->state[b], bad = 0, e;
        if (UNLIKELY(OUTSIDE(s, S))) e = ERR_OBS, bad = s;
        else
            e = learner_act(j, l, b, table_row(j, j->amp, l, s, A * 2), j->values ? j->values + l * S : 0,
                            j->q ? j->q + l * S * A : 0, s, nv->counter, power, &nv->action[b], &bad);
        if (UNLIKELY(e)) {
            nv->status[l] = e, nv->status_value[l] = bad;
            err = err ? err : e;
        }
    }
    return err;
}

/* the move pass: robots [b0, b1) take their actions; next_state, reward, terminated, truncated */
static void nav_move(const NavJob *nv, int64_t b0, int64_t b1) {
    for (int64_t b = b0; b < b1; b++) {
        float reward;
        uint8_t term, trunc;
        if (nv->env == NAV_GRID) { /* the move now, the range cell it lands on fetched for the pass below */
            grid_move(nv, b, nv->action[b], &reward, &term, &trunc);
            __builtin_prefetch(nv->range_table + ((nv->map_id[b] * nv->H + nv->xy[2 * b + 1]) * nv->W + nv->xy[2 * b]) *
                                                     nv->n_ranges);
        } else {
            nv->next_state[b] = corridor_step(nv, b, nv->action[b], &reward, &term, &trunc);
        }
        nv->reward[b] = reward, nv->terminated[b] = term, nv->truncated[b] = trunc;
    }
    if (nv->env == NAV_GRID)
        for (int64_t b = b0; b < b1; b++) nv->next_state[b] = grid_observe(nv, b, nv->action[b]);
}

/* n-step returns (NavRunner(n_step=n); qirl_torch/n_step.py is the readable oracle). Robot b's transition
   (s, a, r) joins its pending list of this episode. When the list holds n, its oldest (s_0, a_0) is updated
   with the return G_0 = r_0 + gamma r_1 + ... + gamma^(n-1) r_(n-1) and the discount gamma^n on the
   successor `next`, and leaves the list. When the episode ends (terminated or truncated), every pending
   transition k, oldest first, is updated with G_k = r_k + gamma G_(k+1) (the rewards to the end) and the
   discount gamma^(m-k) (m pending), bootstrapped from `next` at a truncation, not at a termination, and
   the list is emptied. Returns in float64 (Horner, from the newest), rounded to float32 as the reward;
   discounts gamma^i by repeated float64 products, rounded to float32. Each update reads the tables as the
   previous one left them. 0, or an ERR_ code with *bad (ERR_PENDING: nothing read out of range). */
static int64_t nav_pending_update(const Job *j, const NavJob *nv, int64_t l, int64_t b, int64_t s, int64_t a,
                                  float reward, int64_t next, uint8_t term, uint8_t trunc, float *V, float *Q,
                                  int64_t *bad) {
    const int64_t n = nv->n_step, A = j->A, S = j->S;
    int64_t *ps = nv->pending_state + b * n, *pa = nv->pending_action + b * n, m = nv->pending_count[b];
    float *pr = nv->pending_reward + b * n, power[MAX_ACTIONS], delta;
    if (UNLIKELY(n > NAV_MAX_N_STEP)) return *bad = n, ERR_PENDING;
    if (UNLIKELY(OUTSIDE(m, n))) return *bad = m, ERR_PENDING;
    ps[m] = s, pa[m] = a, pr[m] = reward, m += 1;
    const int ended = term || trunc;
    if (m < n && !ended) return nv->pending_count[b] = m, NATIVE_OK;
    const double gamma = j->gamma[l];
    double ret[NAV_MAX_N_STEP], powers[NAV_MAX_N_STEP + 1];
    ret[m - 1] = (double)pr[m - 1];
    for (int64_t k = m - 2; k >= 0; k--) ret[k] = (double)pr[k] + gamma * ret[k + 1];
    powers[0] = 1.0; /* gamma^i by repeated products, as qirl_torch/n_step.py */
    for (int64_t i = 1; i <= m; i++) powers[i] = powers[i - 1] * gamma;
    const int64_t updates = ended ? m : 1;
    for (int64_t k = 0; k < updates; k++) {
        const int64_t sk = ps[k], ak = pa[k];
        if (UNLIKELY(OUTSIDE(sk, S))) return *bad = sk, ERR_PENDING;
        if (UNLIKELY(OUTSIDE(ak, A))) return *bad = ak, ERR_PENDING;
        const double discount = powers[m - k];
        float *row = table_row(j, j->amp, l, sk, A * 2);
        if (row)
            for (int64_t x = 0; x < A; x++) power[x] = row[2 * x] * row[2 * x] + row[2 * x + 1] * row[2 * x + 1];
        int64_t err = learner_update(j, l, row, power, V, Q, sk, ak, (float)ret[k], next, term, (float)discount,
                                     &delta, bad);
        if (UNLIKELY(err)) return err;
    }
    if (ended) {
        m = 0;
    } else { /* the oldest left: shift the rest down */
        for (int64_t k = 1; k < m; k++) ps[k - 1] = ps[k], pa[k - 1] = pa[k], pr[k - 1] = pr[k];
        m -= 1;
    }
    nv->pending_count[b] = m;
    return NATIVE_OK;
}

/* the update pass of learner l (its robots in order) and its records; 0 or an ERR_ code (status set) */
static int64_t nav_update(const Job *j, const NavJob *nv, int64_t l, int64_t b1, int64_t *n_done) {
    const int64_t S = j->S, A = j->A, R = nv->R, E = nv->E;
    float *V = j->values ? j->values + l * S : 0, *Q = j->q ? j->q + l * S * A : 0, power[MAX_ACTIONS];
    const int active = !nv->finished[l];
    for (int64_t r = 0; r < R; r++) {
        int64_t b = l * R + r, s = nv->state[b], a = nv->action[b], next = nv->next_state[b], bad = 0;
        if (b + NAV_PREFETCH < b1) prefetch_row(j, nv, b + NAV_PREFETCH, 1);
        float reward = nv->reward[b];
        uint8_t term = nv->terminated[b], trunc = nv->truncated[b];
        if (active) {
            float *row = table_row(j, j->amp, l, s, A * 2), delta;
            int64_t err;
            if (nv->n_step > 1) {
                err = nav_pending_update(j, nv, l, b, s, a, reward, next, term, trunc, V, Q, &bad);
            } else {
                if (row) /* the row as the previous robots' updates left it */
                    for (int64_t x = 0; x < A; x++) power[x] = row[2 * x] * row[2 * x] + row[2 * x + 1] * row[2 * x + 1];
                err = learner_update(j, l, row, power, V, Q, s, a, reward, next, term, (float)j->gamma[l], &delta, &bad);
            }
            if (UNLIKELY(err)) {
                nv->status[l] = err, nv->status_value[l] = bad;
                return err;
            }
            nv->episode_steps[b] += 1;
            nv->episode_return[b] += reward;
            if (term || trunc) { /* EnvRunner._record; episodes past E (R > 1, last step) are not recorded */
                int64_t e = nv->episode[l];
                if (e < E) {
                    nv->rec_steps[l * E + e] = nv->episode_steps[b];
                    nv->rec_returns[l * E + e] = nv->episode_return[b];
                    nv->rec_success[l * E + e] = term && reward > 0; /* env_runner.reward_is_positive */
                    nv->rec_terminated[l * E + e] = term;
                }
                nv->episode[l] = e + 1;
                nv->episode_steps[b] = 0, nv->episode_return[b] = 0.0f;
            }
        }
        nv->state[b] = next;
        *n_done += term || trunc;
    }
    if (nv->episode[l] >= E) nv->finished[l] = 1;
    return NATIVE_OK;
}

/* ------------------------------------------------------------------ entry points */
/* One lockstep step of learners [lo, hi) (their robots [lo R, hi R)); returns the number of their robots
   whose episode ended (terminated or truncated), or -1 when a learner failed (status, status_value).
   After a failure the step is incomplete: the runner must not go on. */
int64_t qirl_nav_step(const Job *j, const NavJob *nv, int64_t lo, int64_t hi) {
    int64_t n_done = 0, failed = 0, R = nv->R, per_block = NAV_BLOCK / R > 1 ? NAV_BLOCK / R : 1;
    for (int64_t l = lo; l < hi; l++) nv->status[l] = NATIVE_OK;
    for (int64_t l0 = lo; l0 < hi; l0 += per_block) {
        int64_t l1 = l0 + per_block < hi ? l0 + per_block : hi, b0 = l0 * R, b1 = l1 * R;
        if (UNLIKELY(nav_act(j, nv, b0, b1))) return -1; /* nothing moved in this block */
        nav_move(nv, b0, b1);
        for (int64_t l = l0; l < l1; l++) failed += nav_update(j, nv, l, b1, &n_done) != NATIVE_OK;
    }
    return failed ? -1 : n_done;
}

/* Resets robots [lo, hi) whose episode ended in the last step (terminated or truncated), from the
   uniforms (and noise) of this call, and writes their state index. */
void qirl_nav_reset(const NavJob *nv, int64_t lo, int64_t hi) {
    for (int64_t b = lo; b < hi; b++)
        if (nv->terminated[b] || nv->truncated[b])
            nv->state[b] = nv->env == NAV_GRID ? grid_reset(nv, b) : corridor_reset(nv, b);
}

int64_t qirl_nav_job_size(void) { return (int64_t)sizeof(NavJob); }

#define LAYOUT_T NavJob
DEFINE_LAYOUT(qirl_nav_job, NAV_FIELDS)
#undef LAYOUT_T
