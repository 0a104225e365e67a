/* Baseline for `headstart env bench --task procgen:*`: steps procgen's libenv.so straight
 * from C (dlopen, the libenv C API, no wrapper at all), with the same options, buffer layout
 * and a uniform-random policy, and prints one JSON line. Built and run by
 * benches/procgen_bench.sh. Struct layouts as in docs/PROCGEN.md section 1. */
#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

struct option { char name[128]; int dtype; int count; void *data; };
struct options { struct option *items; int count; };
struct buffers { void **ob; float *rew; uint8_t *first; void **info; void **ac; };

typedef void *(*make_fn)(int, struct options);
typedef void (*set_buffers_fn)(void *, struct buffers *);
typedef void (*handle_fn)(void *);

static struct option opt_int(const char *name, int32_t *value) {
    struct option o; memset(&o, 0, sizeof o);
    strncpy(o.name, name, 127); o.dtype = 2; o.count = 1; o.data = value;
    return o;
}
static struct option opt_bytes(const char *name, const void *data, int count) {
    struct option o; memset(&o, 0, sizeof o);
    strncpy(o.name, name, 127); o.dtype = 1; o.count = count; o.data = (void *)data;
    return o;
}

static double clock_seconds(clockid_t clock) {
    struct timespec ts; clock_gettime(clock, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: %s LIBENV_SO RESOURCE_ROOT GAME NUM_ENVS TOTAL_STEPS NUM_LEVELS\n", argv[0]);
        return 2;
    }
    const char *game = argv[3];
    int num = atoi(argv[4]);
    long total_steps = atol(argv[5]);
    int32_t num_levels = atoi(argv[6]), start_level = 0, num_actions = 15, rand_seed = 0;
    int32_t num_threads = 0, debug_mode = 0, distribution_mode = 0;
    uint8_t yes = 1, no = 0;

    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 1; }
    make_fn make = (make_fn)dlsym(lib, "libenv_make");
    set_buffers_fn set_buffers = (set_buffers_fn)dlsym(lib, "libenv_set_buffers");
    handle_fn act = (handle_fn)dlsym(lib, "libenv_act");
    handle_fn observe = (handle_fn)dlsym(lib, "libenv_observe");
    handle_fn close_env = (handle_fn)dlsym(lib, "libenv_close");

    struct option items[] = {
        opt_bytes("env_name", game, (int)strlen(game)),
        opt_int("num_levels", &num_levels),
        opt_int("start_level", &start_level),
        opt_int("num_actions", &num_actions),
        opt_bytes("use_sequential_levels", &no, 1),
        opt_int("debug_mode", &debug_mode),
        opt_int("rand_seed", &rand_seed),
        opt_int("num_threads", &num_threads),
        opt_bytes("render_human", &no, 1),
        opt_bytes("resource_root", argv[2], (int)strlen(argv[2])),
        opt_bytes("center_agent", &yes, 1),
        opt_bytes("use_generated_assets", &no, 1),
        opt_bytes("use_monochrome_assets", &no, 1),
        opt_bytes("restrict_themes", &no, 1),
        opt_bytes("use_backgrounds", &yes, 1),
        opt_bytes("paint_vel_info", &no, 1),
        opt_int("distribution_mode", &distribution_mode),
    };
    struct options opts = { items, (int)(sizeof items / sizeof items[0]) };
    void *env = make(num, opts);

    uint8_t *obs = malloc((size_t)num * 64 * 64 * 3);
    float *rew = calloc(num, sizeof(float));
    uint8_t *first = calloc(num, 1);
    int32_t *actions = calloc(num, sizeof(int32_t));
    int32_t *prev_seed = calloc(num, 4), *level_seed = calloc(num, 4);
    uint8_t *prev_complete = calloc(num, 1);
    void **ob = malloc(num * sizeof(void *)), **ac = malloc(num * sizeof(void *));
    void **info = malloc(3 * num * sizeof(void *));
    for (int e = 0; e < num; e++) {
        ob[e] = obs + (size_t)e * 64 * 64 * 3;
        ac[e] = &actions[e];
        info[e] = &prev_seed[e];
        info[num + e] = &prev_complete[e];
        info[2 * num + e] = &level_seed[e];
    }
    struct buffers bufs = { ob, rew, first, info, ac };
    set_buffers(env, &bufs);
    observe(env);

    uint64_t rng = 0x9e3779b97f4a7c15ull;
    long vector_steps = (total_steps + num - 1) / num, episodes = 0;
    double start = clock_seconds(CLOCK_MONOTONIC), cpu_start = clock_seconds(CLOCK_THREAD_CPUTIME_ID);
    for (long t = 0; t < vector_steps; t++) {
        for (int e = 0; e < num; e++) {
            rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17;
            actions[e] = (int32_t)(rng % 15);
        }
        act(env);
        observe(env);
        for (int e = 0; e < num; e++) episodes += first[e];
    }
    double seconds = clock_seconds(CLOCK_MONOTONIC) - start;
    double cpu_seconds = clock_seconds(CLOCK_THREAD_CPUTIME_ID) - cpu_start;
    long steps = vector_steps * num;
    printf("{\"task\":\"procgen:%s\",\"impl\":\"c-libenv\",\"envs\":%d,\"threads\":1,"
           "\"steps\":%ld,\"episodes\":%ld,\"seconds\":%.6f,\"steps_per_sec\":%.1f,"
           "\"cpu_seconds\":%.6f,\"steps_per_cpu_sec\":%.1f}\n",
           game, num, steps, episodes, seconds, steps / seconds, cpu_seconds, steps / cpu_seconds);
    close_env(env);
    return 0;
}
