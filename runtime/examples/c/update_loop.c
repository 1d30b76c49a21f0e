/* A C host for unidex-runtime, shaped like a ros2_control controller: on_activate() sets the
 * runtime up once (memory, limits, policy), update() is called every 1 ms period and turns the
 * latest observation into joint commands. Usage: update_loop POLICY_BLOB N_OBS
 * Exits 0 and prints "ok ..." when every command respected the position and velocity limits. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "unidex_runtime.h"

#define PERIOD_NS 1000000ull

typedef struct {
    void *memory;            /* caller-provided storage for the opaque controller */
    UnidexController *ctrl;  /* handle into `memory` */
    uint8_t *blob;           /* policy bytes; must outlive the controller */
    size_t n_obs;
    float obs[4096];
    float joint_position[UNIDEX_N_ACT];
    float joint_velocity[UNIDEX_N_ACT];
    UnidexLimits limits;
} HandController;

static void hand_limits(UnidexLimits *l) {
    memset(l, 0, sizeof *l);
    for (int j = 0; j < UNIDEX_N_ACT; ++j) {
        if (j < 3) {
            l->position_min[j] = -0.5f; l->position_max[j] = 0.5f;
            l->velocity_max[j] = 0.5f; l->acceleration_max[j] = 5.0f;
        } else if (j < 6) {
            l->position_min[j] = -3.0f; l->position_max[j] = 3.0f;
            l->velocity_max[j] = 2.0f; l->acceleration_max[j] = 20.0f;
        } else {
            l->position_min[j] = -0.3f; l->position_max[j] = 1.6f;
            l->velocity_max[j] = 4.0f; l->acceleration_max[j] = 60.0f;
        }
        l->effort_max[j] = INFINITY;
        l->stiffness[j] = 0.0f;
        l->safe_position[j] = 0.0f;
        l->ramp_velocity[j] = 0.1f;
    }
    l->safe_position[2] = 0.3f;
    l->workspace_axes[0] = 0; l->workspace_axes[1] = 1; l->workspace_axes[2] = 2;
    for (int k = 0; k < 3; ++k) { l->workspace_min[k] = -0.4f; l->workspace_max[k] = 0.4f; }
    l->workspace_min[2] = 0.05f; /* table height + margin */
    l->cartesian_speed_max = 0.4f;
    l->coupling_count = 1; /* distal joint at most 0.2 rad beyond the middle joint of finger 0 */
    l->couplings[0] = (UnidexCoupling){ .i = 8, .j = 7, .a_i = 1.0f, .a_j = -1.0f, .bound = 0.2f };
}

static int read_file(const char *path, uint8_t **data, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return -1;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    *data = malloc((size_t)n);
    if (!*data || fread(*data, 1, (size_t)n, f) != (size_t)n) { fclose(f); return -1; }
    fclose(f);
    *len = (size_t)n;
    return 0;
}

/* ros2_control: on_activate(). */
static int on_activate(HandController *hc, const char *blob_path, size_t n_obs) {
    size_t blob_len = 0;
    if (read_file(blob_path, &hc->blob, &blob_len) != 0) return -100;
    size_t align = unidex_controller_align();
    size_t size = (unidex_controller_size() + align - 1) / align * align;
    hc->memory = aligned_alloc(align, size);
    if (!hc->memory) return -101;
    UnidexConfig config = { .tick_hz = 1000, .policy_hz = 100, .stale_after_ticks = 0, .hold_ticks = 0 };
    hand_limits(&hc->limits);
    int rc = unidex_controller_init(hc->memory, size, &config, &hc->limits, &hc->ctrl);
    if (rc != UNIDEX_OK) return rc;
    if ((rc = unidex_controller_load_policy(hc->ctrl, hc->blob, blob_len)) != UNIDEX_OK) return rc;
    if ((rc = unidex_controller_set_kernel(hc->ctrl, unidex_best_kernel())) != UNIDEX_OK) return rc;
    hc->n_obs = n_obs;
    for (int j = 0; j < UNIDEX_N_ACT; ++j) { hc->joint_position[j] = 0.1f; hc->joint_velocity[j] = 0.0f; }
    hc->joint_position[2] = 0.2f;
    return unidex_controller_start(hc->ctrl, 0, hc->joint_position);
}

/* ros2_control: update(time, period). The observation would come from state interfaces. */
static int update(HandController *hc, uint64_t now_ns, UnidexCommand *cmd) {
    for (size_t i = 0; i < hc->n_obs; ++i)
        hc->obs[i] = 0.5f * sinf(0.001f * (float)(now_ns / PERIOD_NS) + (float)i);
    UnidexObservation obs = {
        .stamp_ns = now_ns,
        .values = hc->obs,
        .n_values = hc->n_obs,
        .joint_position = hc->joint_position,
        .joint_velocity = hc->joint_velocity,
    };
    int rc = unidex_controller_tick(hc->ctrl, now_ns, &obs, cmd);
    memcpy(hc->joint_position, cmd->position, sizeof hc->joint_position); /* ideal tracking */
    return rc;
}

int main(int argc, char **argv) {
    if (argc != 3) { fprintf(stderr, "usage: %s POLICY_BLOB N_OBS\n", argv[0]); return 2; }
    HandController hc;
    memset(&hc, 0, sizeof hc);
    int rc = on_activate(&hc, argv[1], (size_t)atoi(argv[2]));
    if (rc != UNIDEX_OK) { fprintf(stderr, "activate failed: %d\n", rc); return 1; }
    UnidexCommand cmd, prev;
    memset(&prev, 0, sizeof prev);
    int policy_steps = 0;
    for (int t = 1; t <= 2000; ++t) {
        if (update(&hc, (uint64_t)t * PERIOD_NS, &cmd) != UNIDEX_OK) return 1;
        policy_steps += (int)cmd.policy_step;
        for (int j = 0; j < UNIDEX_N_ACT; ++j) {
            if (cmd.position[j] < hc.limits.position_min[j] || cmd.position[j] > hc.limits.position_max[j]) {
                fprintf(stderr, "tick %d joint %d outside position limits\n", t, j);
                return 1;
            }
            if (t > 1 && fabsf(cmd.position[j] - prev.position[j]) > hc.limits.velocity_max[j] * 1e-3f * 1.0001f) {
                fprintf(stderr, "tick %d joint %d over the velocity limit\n", t, j);
                return 1;
            }
        }
        if (cmd.position[2] < hc.limits.workspace_min[2]) { fprintf(stderr, "below the table\n"); return 1; }
        if (cmd.fault != 0) { fprintf(stderr, "fault %u\n", cmd.fault); return 1; }
        prev = cmd;
    }
    printf("ok policy_steps=%d mode=%u kernel=%u root_z=%.4f\n", policy_steps, cmd.mode, unidex_best_kernel(),
           (double)cmd.position[2]);
    unidex_controller_destroy(hc.ctrl);
    free(hc.memory);
    free(hc.blob);
    return 0;
}
