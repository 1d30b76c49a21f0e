/* Software in the loop through the C ABI: this program is the controller of a ros2_control-style
 * hardware loop, and `unidex sil --bridge THIS_PROGRAM` is its robot (the simulated hand, on a
 * simulated 1 kHz clock). It reads requests from stdin and answers on stdout, so the place of the
 * runtime in a host's update() is exactly what a robot integration writes:
 *
 *   on_configure / on_activate   INIT: controller memory, config, limits, policy, kernel
 *                                START: the measured pose, at the time the loop starts
 *   update(time, period)         TICK: the latest sensor sample in, one command out
 *   (an operator's reset)        CLEAR: clear a latched fault
 *   on_deactivate                QUIT
 *
 * Wire format (little-endian, what the host's `trainer/src/sil_bridge.rs` writes): every request
 * starts with a u32 op; every reply starts with an i32 status (the C ABI's return code).
 *   INIT  (1): u32 tick_hz, policy_hz, stale_after_ticks, hold_ticks; the limits as 9 arrays of
 *              UNIDEX_N_ACT f32 (position_min, position_max, velocity_max, acceleration_max,
 *              effort_max, stiffness, damping, safe_position, ramp_velocity), u32 workspace
 *              axes[3], f32 workspace_min[3], workspace_max[3], f32 cartesian_speed_max,
 *              u32 coupling_count, UNIDEX_MAX_COUPLINGS × (u32 i, u32 j, f32 a_i, a_j, bound);
 *              u32 n_obs; u64 blob length; the blob.       Reply: i32, u32 kernel used.
 *   START (2): u64 now_ns; f32 position[UNIDEX_N_ACT].    Reply: i32.
 *   TICK  (3): u64 now_ns, u64 sample stamp_ns; f32 values[n_obs].
 *              Reply: i32; u64 stamp_ns; f32 position[N], velocity[N]; u32 mode, limited, fault,
 *              policy_step (the UnidexCommand fields in order).
 *   CLEAR (4): nothing.                                   Reply: i32.
 *   QUIT  (5): nothing.                                   Reply: i32, then exit 0.
 * Nothing allocates after INIT; a short read (the host went away) ends the program with status 3. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "unidex_runtime.h"

enum { OP_INIT = 1, OP_START = 2, OP_TICK = 3, OP_CLEAR = 4, OP_QUIT = 5 };

typedef struct {
    void *memory;
    UnidexController *ctrl;
    uint8_t *blob;   /* must outlive the controller */
    uint32_t n_obs;
    float obs[UNIDEX_MAX_WIDTH];
} Bridge;

static void get(void *dst, size_t n) {
    if (n && fread(dst, 1, n, stdin) != n) exit(3);
}
static uint32_t get_u32(void) { uint32_t v; get(&v, sizeof v); return v; }
static uint64_t get_u64(void) { uint64_t v; get(&v, sizeof v); return v; }
static void put(const void *src, size_t n) {
    if (fwrite(src, 1, n, stdout) != n) exit(3);
}
static void put_i32(int32_t v) { put(&v, sizeof v); }

/* ros2_control: on_configure() + on_activate() up to the first measured pose. */
static int32_t on_init(Bridge *b, uint32_t *kernel) {
    UnidexConfig config;
    config.tick_hz = get_u32();
    config.policy_hz = get_u32();
    config.stale_after_ticks = get_u32();
    config.hold_ticks = get_u32();
    UnidexLimits l;
    memset(&l, 0, sizeof l);
    float *arrays[9] = { l.position_min, l.position_max, l.velocity_max, l.acceleration_max,
                         l.effort_max, l.stiffness, l.damping, l.safe_position, l.ramp_velocity };
    for (int a = 0; a < 9; ++a) get(arrays[a], sizeof(float) * UNIDEX_N_ACT);
    for (int k = 0; k < 3; ++k) l.workspace_axes[k] = (uint16_t)get_u32();
    get(l.workspace_min, sizeof l.workspace_min);
    get(l.workspace_max, sizeof l.workspace_max);
    get(&l.cartesian_speed_max, sizeof l.cartesian_speed_max);
    l.coupling_count = get_u32();
    for (int c = 0; c < UNIDEX_MAX_COUPLINGS; ++c) {
        l.couplings[c].i = (uint16_t)get_u32();
        l.couplings[c].j = (uint16_t)get_u32();
        get(&l.couplings[c].a_i, sizeof(float));
        get(&l.couplings[c].a_j, sizeof(float));
        get(&l.couplings[c].bound, sizeof(float));
    }
    b->n_obs = get_u32();
    uint64_t len = get_u64();
    if (b->n_obs > UNIDEX_MAX_WIDTH || b->memory) return UNIDEX_ERR_POLICY;
    b->blob = malloc(len ? (size_t)len : 1);
    if (!b->blob) return UNIDEX_ERR_BLOB;
    get(b->blob, (size_t)len);
    size_t align = unidex_controller_align();
    size_t size = (unidex_controller_size() + align - 1) / align * align;
    b->memory = aligned_alloc(align, size);
    if (!b->memory) return UNIDEX_ERR_SIZE;
    int32_t rc = unidex_controller_init(b->memory, size, &config, &l, &b->ctrl);
    if (rc != UNIDEX_OK) return rc;
    if ((rc = unidex_controller_load_policy(b->ctrl, b->blob, (size_t)len)) != UNIDEX_OK) return rc;
    *kernel = unidex_best_kernel();
    return unidex_controller_set_kernel(b->ctrl, *kernel);
}

/* ros2_control: update(time, period): read the state interfaces (here: the sample on stdin), run
 * the runtime, write the command interfaces (here: stdout). */
static void update(Bridge *b) {
    uint64_t now_ns = get_u64();
    UnidexObservation obs;
    obs.stamp_ns = get_u64();
    get(b->obs, sizeof(float) * b->n_obs);
    obs.values = b->obs;
    obs.n_values = b->n_obs;
    obs.joint_position = NULL; /* the policy's observation already holds the joint state */
    obs.joint_velocity = NULL;
    UnidexCommand cmd;
    memset(&cmd, 0, sizeof cmd);
    int32_t rc = b->ctrl ? unidex_controller_tick(b->ctrl, now_ns, &obs, &cmd) : UNIDEX_ERR_NULL;
    put_i32(rc);
    put(&cmd.stamp_ns, sizeof cmd.stamp_ns);
    put(cmd.position, sizeof cmd.position);
    put(cmd.velocity, sizeof cmd.velocity);
    put(&cmd.mode, sizeof cmd.mode);
    put(&cmd.limited, sizeof cmd.limited);
    put(&cmd.fault, sizeof cmd.fault);
    put(&cmd.policy_step, sizeof cmd.policy_step);
}

int main(void) {
    Bridge b;
    memset(&b, 0, sizeof b);
    for (;;) {
        uint32_t op = get_u32();
        if (op == OP_INIT) {
            uint32_t kernel = 0;
            int32_t rc = on_init(&b, &kernel);
            put_i32(rc);
            put(&kernel, sizeof kernel);
        } else if (op == OP_START) {
            uint64_t now_ns = get_u64();
            float pose[UNIDEX_N_ACT];
            get(pose, sizeof pose);
            put_i32(b.ctrl ? unidex_controller_start(b.ctrl, now_ns, pose) : UNIDEX_ERR_NULL);
        } else if (op == OP_TICK) {
            update(&b);
        } else if (op == OP_CLEAR) {
            if (b.ctrl) unidex_controller_clear_fault(b.ctrl);
            put_i32(b.ctrl ? UNIDEX_OK : UNIDEX_ERR_NULL);
        } else if (op == OP_QUIT) {
            put_i32(UNIDEX_OK);
            fflush(stdout);
            break;
        } else {
            fprintf(stderr, "sil_bridge: unknown request %u\n", op);
            return 4;
        }
        if (fflush(stdout) != 0) return 3; /* the host waits for every reply */
    }
    if (b.ctrl) unidex_controller_destroy(b.ctrl);
    free(b.memory);
    free(b.blob);
    return 0;
}
