/* twrbalance (C): the table-driven balancing controller for an EV3 two-wheeled robot.

   The C runtime of twrctl's on-brick program: C89, libc and libm only (and the
   C library's threads for the watchdog), cross-compiled for ev3dev's armel
   userland (ARMv5TE, soft-float, static). It does what twrbalance.py does,
   step for step and in the same order (the same sysfs reads and writes, the
   same clock requests, the same arithmetic in the same order, so that both
   give the same duty on the same sensor readings): the same table.json and
   config.json, calibration, drift tracking, wheel-rate estimator, start cue
   and start-up timing check, safety stops (tilt, saturation, overrun, period,
   watchdog, heartbeat, signals), log format and exit codes. Read
   twrbalance.py's docstring for the sequence; this file follows it.

   Exit codes: 0 stopped on request or after the duration; 1 unexpected error;
   2 bad table or config; 3 device missing; 4 calibration or start refused;
   5 fell; 6 loop overrun or stalled; 7 another instance is running; 8 the
   brick cannot hold the table's period; 9 the host's connection was lost.

   Test mode only: with TWRCTL_LOCKSTEP=<unix socket> a simulator owns the
   clock, as for the Python program. */
#define _GNU_SOURCE
#define _FILE_OFFSET_BITS 64 /* readdir of 64-bit inodes (qemu-arm on a 64-bit host too) */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <sched.h>
#include <time.h>
#include <unistd.h>

#include "json.h"
#include "sha256.h"

#define PROGRAM_VERSION 3 /* 3: whole-body start timing, wheels zeroed at the start,
                             --link-timeout / --detached, LED + tone states, log format 2 */
#define LOG_FORMAT 2
#define RUNTIME "c"
#define C_RUNTIME_VERSION 1
#define LOCKSTEP_ENV "TWRCTL_LOCKSTEP"
#define ROOT_ENV "TWRCTL_SYSFS_ROOT"
#define MAX_FALL_LIMIT_DEG 60.0
#define LARGE_MOTOR "lego-ev3-l-motor"
#define GYRO_DRIVER "lego-ev3-gyro"
#define GYRO_RATE "GYRO-RATE"
#define MSG 2048
#define PATHN 1024

/* as CPython's math.radians and math.degrees (Py_MATH_PI / 180.0, 180.0 / Py_MATH_PI) */
static const double DEG2RAD = 3.14159265358979323846 / 180.0;
static const double RAD2DEG = 180.0 / 3.14159265358979323846;

/* ------------------------------------------------------------------ stops */

enum { R_STOPPED, R_DURATION, R_ERROR, R_CONFIG, R_DEVICE, R_CALIBRATION, R_FELL,
       R_OVERRUN, R_BUSY, R_PERIOD, R_LOST };
static const char *const REASON[] = {"stopped", "duration", "error", "config", "device",
                                     "calibration", "fell", "overrun", "busy", "period",
                                     "lost"};
static const int EXIT_CODE[] = {0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9};

typedef struct {
    int reason;
    char msg[MSG];
} Outcome;

static jmp_buf *g_jmp;     /* where a Stop lands (the innermost try) */
static Outcome g_out;      /* the Stop in flight */

static void say(const char *fmt, ...)
{
    va_list ap;
    char buf[MSG + 64];
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    fprintf(stderr, "twrbalance: %s\n", buf);
    fflush(stderr);
}

static void stop_with(int reason, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(g_out.msg, sizeof g_out.msg, fmt, ap);
    va_end(ap);
    g_out.reason = reason;
    longjmp(*g_jmp, 1);
}

/* ------------------------------------------------------------------ signals */

static volatile sig_atomic_t g_stopping = 0; /* set by the first signal and by the stop */
static volatile sig_atomic_t g_sig = 0;      /* the first signal's number */
static volatile sig_atomic_t g_fired = 0;    /* the watchdog stopped the motors */
static int g_in_stop = 0;                    /* in the final stop: never raise again */
static Outcome g_fired_out;                  /* the watchdog's reason */

static const int CATCH[] = {SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2, SIGPIPE,
                            SIGALRM, SIGVTALRM, SIGPROF, SIGXCPU, SIGXFSZ, SIGPWR, SIGTSTP,
                            SIGTTIN, SIGTTOU};
#define NCATCH ((int)(sizeof CATCH / sizeof CATCH[0]))

static const char *signame(int s)
{
    switch (s) {
    case SIGINT: return "SIGINT";
    case SIGTERM: return "SIGTERM";
    case SIGHUP: return "SIGHUP";
    case SIGQUIT: return "SIGQUIT";
    case SIGUSR1: return "SIGUSR1";
    case SIGUSR2: return "SIGUSR2";
    case SIGPIPE: return "SIGPIPE";
    case SIGALRM: return "SIGALRM";
    case SIGVTALRM: return "SIGVTALRM";
    case SIGPROF: return "SIGPROF";
    case SIGXCPU: return "SIGXCPU";
    case SIGXFSZ: return "SIGXFSZ";
    case SIGPWR: return "SIGPWR";
    case SIGTSTP: return "SIGTSTP";
    case SIGTTIN: return "SIGTTIN";
    case SIGTTOU: return "SIGTTOU";
    }
    return "signal";
}

/* The first signal ends the run; any later one is ignored, so it cannot interrupt the
   motor stop (no SA_RESTART: a blocked call returns, and the loop sees the stop). */
static void on_signal(int s)
{
    if (g_stopping)
        return;
    g_stopping = 1;
    g_sig = s;
}

static void set_handlers(void (*h)(int))
{
    struct sigaction sa;
    int k;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = h;
    sigfillset(&sa.sa_mask);
    sa.sa_flags = 0;
    for (k = 0; k < NCATCH; k++)
        sigaction(CATCH[k], &sa, NULL);
}

/* A pending signal becomes the run's Stop (outside the final stop). */
static void check_signal(void)
{
    if (!g_sig || g_in_stop)
        return;
    if (g_fired)
        stop_with(g_fired_out.reason, "%s", g_fired_out.msg);
    stop_with(R_STOPPED, "stopped by %s", signame(g_sig));
}

/* After EINTR: the stop if a signal is pending, else try again (returns 1). */
static int again_after_eintr(void)
{
    check_signal();
    return 1;
}

/* ------------------------------------------------------------------ small things */

static int is_finite(double v)
{
    return v == v && v - v == 0.0;
}

static double clampd(double v, double lim)
{
    return v > lim ? lim : (v < -lim ? -lim : v);
}

/* Python's round() to an int: halves to even (the default rounding mode). */
static long round_even(double v)
{
    return (long)rint(v);
}

static double mono(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static const char *strerr(int e)
{
    return strerror(e);
}

/* Python's OSError text: [Errno N] message: 'path' */
static void oserror(char *buf, size_t n, int e, const char *path)
{
    snprintf(buf, n, "[Errno %d] %s: '%s'", e, strerr(e), path);
}

static void join(char *out, const char *a, const char *b)
{
    if (a[0] && a[strlen(a) - 1] == '/')
        snprintf(out, PATHN, "%s%s", a, b);
    else
        snprintf(out, PATHN, "%s/%s", a, b);
}

static int exists(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0;
}

static int is_dir(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static void strip(char *s)
{
    size_t n = strlen(s), k = 0;
    while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\n' || s[n - 1] == '\t'
                     || s[n - 1] == '\r' || s[n - 1] == '\f' || s[n - 1] == '\v'))
        s[--n] = 0;
    while (s[k] == ' ' || s[k] == '\n' || s[k] == '\t' || s[k] == '\r')
        k++;
    if (k)
        memmove(s, s + k, n - k + 1);
}

/* Python's int() of a file's bytes: surrounding white space, a sign, digits; 0 if not. */
static int parse_int(const char *s, long *out)
{
    char buf[80];
    char *end;
    size_t k;
    strncpy(buf, s, sizeof buf - 1);
    buf[sizeof buf - 1] = 0;
    strip(buf);
    if (!buf[0])
        return 0;
    for (k = (buf[0] == '-' || buf[0] == '+') ? 1 : 0; buf[k]; k++)
        if (buf[k] < '0' || buf[k] > '9')
            return 0;
    if (k == 1 && (buf[0] == '-' || buf[0] == '+'))
        return 0;
    errno = 0;
    *out = strtol(buf, &end, 10);
    return errno == 0;
}

static int g_dev_setup = 0; /* finding and setting up the devices */
static const char *g_realtime = NULL; /* --realtime: what was applied (go_realtime) */

/* An OSError: Stop("device") while setting the devices up, else an unexpected error. */
static void device_oserror(int e, const char *path)
{
    char buf[PATHN + 128];
    oserror(buf, sizeof buf, e, path);
    if (g_dev_setup)
        stop_with(R_DEVICE, "cannot use a device: %s", buf);
    stop_with(R_ERROR, "unexpected error: %s: %s", e == ENOENT ? "FileNotFoundError"
              : "OSError", buf);
}

static int read_text(const char *path, char *buf, size_t n)
{
    int fd;
    ssize_t got;
    size_t total = 0;
    while ((fd = open(path, O_RDONLY)) < 0 && errno == EINTR && again_after_eintr())
        ;
    if (fd < 0)
        return -1;
    for (;;) {
        got = read(fd, buf + total, n - 1 - total);
        if (got < 0 && errno == EINTR && again_after_eintr())
            continue;
        if (got <= 0)
            break;
        total += (size_t)got;
        if (total >= n - 1)
            break;
    }
    close(fd);
    buf[total] = 0;
    if (got < 0)
        return -1;
    return 0;
}

/* read_attr: the file's text, stripped; an error is a device error */
static void read_attr(const char *path, char *buf, size_t n)
{
    if (read_text(path, buf, n) != 0)
        device_oserror(errno, path);
    strip(buf);
}

static int write_text(const char *path, const char *text)
{
    int fd, e;
    ssize_t w;
    size_t n = strlen(text);
    while ((fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0644)) < 0 && errno == EINTR
           && again_after_eintr())
        ;
    if (fd < 0)
        return -1;
    while ((w = write(fd, text, n)) < 0 && errno == EINTR && again_after_eintr())
        ;
    e = errno;
    close(fd);
    errno = e;
    return w == (ssize_t)n ? 0 : -1;
}

static void write_attr(const char *path, const char *text)
{
    if (write_text(path, text) != 0)
        device_oserror(errno, path);
}

/* ------------------------------------------------------------------ config */

typedef struct {
    const char *key;
    const char *text; /* the default as JSON (as Python's json.dumps writes it) */
} Default;

static const Default DEFAULTS[] = {
    {"battery_refresh_s", "0.5"}, {"calibration_attempts", "3"},
    {"calibration_dt_s", "0.005"}, {"calibration_s", "1.0"},
    {"calibration_settle_s", "0.1"}, {"calibration_spread_deg_s", "2.0"},
    {"duration_s", "null"}, {"fall_limit_deg", "40.0"}, {"gyro_drift_tau_s", "10.0"},
    {"gyro_port", "null"}, {"gyro_sign", "1"}, {"initial_pitch_deg", "0.0"},
    {"left_motor", "\"outD\""}, {"left_polarity", "null"}, {"live_every_s", "0.5"},
    {"log_dir", "\"logs\""}, {"log_every", "1"}, {"max_gyro_offset_deg_s", "10.0"},
    {"min_battery_v", "5.5"}, {"overrun_limit_s", "0.25"}, {"period_margin", "1.5"},
    {"period_stop", "0.25"}, {"period_warn", "0.1"}, {"period_window_s", "1.0"},
    {"polarity", "\"normal\""}, {"right_motor", "\"outA\""}, {"right_polarity", "null"},
    {"saturation_fall_s", "1.0"}, {"start_countdown_s", "3.0"},
    {"start_still_deg_s", "15.0"}, {"start_wait_s", "60.0"}, {"start_within_deg", "5.0"},
    {"stop_action", "\"coast\""}, {"timing_loops", "50"}, {"watchdog_s", "null"},
    {"wheel_rate", "\"speed\""}, {"wheel_rate_window", "5"},
};
#define NDEFAULTS ((int)(sizeof DEFAULTS / sizeof DEFAULTS[0]))

typedef struct {
    JV *doc; /* the merged settings, as JSON (written to --check and the log header) */
    const char *left_motor, *right_motor, *gyro_port, *polarity, *left_polarity,
        *right_polarity, *stop_action, *wheel_rate, *log_dir;
    double gyro_sign, fall_limit_deg, saturation_fall_s, initial_pitch_deg, calibration_s,
        calibration_dt_s, calibration_settle_s, calibration_spread_deg_s,
        calibration_attempts, max_gyro_offset_deg_s, gyro_drift_tau_s, wheel_rate_window,
        battery_refresh_s, min_battery_v, overrun_limit_s, watchdog_s, period_margin,
        period_warn, period_stop, period_window_s, timing_loops, start_within_deg,
        start_still_deg_s, start_countdown_s, start_wait_s, live_every_s, duration_s,
        log_every;
    int has_watchdog, has_duration;
} Config;

static int is_num(const JV *v)
{
    return v != NULL && v->type == J_NUM && is_finite(v->num);
}

static const char *default_text(const char *key)
{
    int k;
    for (k = 0; k < NDEFAULTS; k++)
        if (strcmp(DEFAULTS[k].key, key) == 0)
            return DEFAULTS[k].text;
    return NULL;
}

static double num_of(const JV *doc, const char *key)
{
    return json_get(doc, key)->num;
}

static const char *str_of(const JV *doc, const char *key)
{
    JV *v = json_get(doc, key);
    return v->type == J_STR ? v->str : NULL;
}

static void rep(const JV *doc, const char *key, char *buf)
{
    json_repr(json_get(doc, key), buf, 200);
}

/* The settings merged over DEFAULTS, or Stop(config) naming the bad one. */
static void check_config(JV *settings, const char *path, Config *c)
{
    JV *cfg = json_new(J_OBJ);
    char err[256], r[256];
    int k;
    static const char *const POS[] = {
        "fall_limit_deg", "calibration_s", "calibration_dt_s", "calibration_attempts",
        "calibration_spread_deg_s", "max_gyro_offset_deg_s", "battery_refresh_s",
        "overrun_limit_s", "log_every", "wheel_rate_window", "saturation_fall_s",
        "period_warn", "period_stop", "period_window_s", "timing_loops",
        "start_within_deg", "start_still_deg_s", "start_wait_s"};
    static const char *const NONNEG[] = {"calibration_settle_s", "gyro_drift_tau_s",
                                         "min_battery_v", "start_countdown_s",
                                         "live_every_s"};
    char unknown[MSG];
    for (k = 0; k < NDEFAULTS; k++)
        json_set(cfg, DEFAULTS[k].key, json_parse(DEFAULTS[k].text, err, sizeof err));
    unknown[0] = 0;
    {
        /* unknown keys, sorted (the settings' own order is kept for the merge) */
        int i, j, m = 0;
        const char *names[256];
        for (i = 0; i < settings->n && m < 256; i++) {
            int dup = 0;
            if (default_text(settings->keys[i]) != NULL)
                continue;
            for (j = 0; j < m; j++)
                dup |= strcmp(names[j], settings->keys[i]) == 0;
            if (!dup)
                names[m++] = settings->keys[i];
        }
        for (i = 1; i < m; i++)
            for (j = i; j > 0 && strcmp(names[j - 1], names[j]) > 0; j--) {
                const char *t = names[j];
                names[j] = names[j - 1];
                names[j - 1] = t;
            }
        for (i = 0; i < m; i++) {
            if (i)
                strncat(unknown, ", ", sizeof unknown - strlen(unknown) - 1);
            strncat(unknown, names[i], sizeof unknown - strlen(unknown) - 1);
        }
        if (m) {
            char known[MSG];
            known[0] = 0;
            for (k = 0; k < NDEFAULTS; k++) {
                if (k)
                    strcat(known, ", ");
                strcat(known, DEFAULTS[k].key);
            }
            stop_with(R_CONFIG, "%s: unknown setting(s) %s (known: %s)", path, unknown, known);
        }
    }
    for (k = 0; k < settings->n; k++)
        json_set(cfg, settings->keys[k], json_get(settings, settings->keys[k]));
    for (k = 0; k < NDEFAULTS; k++) {
        const char *d = DEFAULTS[k].text;
        JV *v = json_get(cfg, DEFAULTS[k].key);
        if (d[0] == '"' && v->type != J_STR) {
            json_repr(v, r, 200);
            stop_with(R_CONFIG, "%s: %s must be a string, got %s", path, DEFAULTS[k].key, r);
        }
        if ((d[0] == '-' || (d[0] >= '0' && d[0] <= '9')) && !is_num(v)) {
            json_repr(v, r, 200);
            stop_with(R_CONFIG, "%s: %s must be a number, got %s", path, DEFAULTS[k].key, r);
        }
    }
    for (k = 0; k < (int)(sizeof POS / sizeof POS[0]); k++) {
        if (!(num_of(cfg, POS[k]) > 0)) {
            rep(cfg, POS[k], r);
            stop_with(R_CONFIG, "%s: %s must be > 0, got %s", path, POS[k], r);
        }
    }
    for (k = 0; k < (int)(sizeof NONNEG / sizeof NONNEG[0]); k++) {
        if (num_of(cfg, NONNEG[k]) < 0) {
            rep(cfg, NONNEG[k], r);
            stop_with(R_CONFIG, "%s: %s must be >= 0, got %s", path, NONNEG[k], r);
        }
    }
    if (!(num_of(cfg, "fall_limit_deg") <= MAX_FALL_LIMIT_DEG)) {
        rep(cfg, "fall_limit_deg", r);
        stop_with(R_CONFIG, "%s: fall_limit_deg must be in (0, %g] deg, got %s: beyond it "
                  "the robot lies on the floor with its motors driving", path,
                  MAX_FALL_LIMIT_DEG, r);
    }
    if (!(num_of(cfg, "period_margin") >= 1)) {
        rep(cfg, "period_margin", r);
        stop_with(R_CONFIG, "%s: period_margin must be >= 1, got %s", path, r);
    }
    if (!(num_of(cfg, "period_warn") < num_of(cfg, "period_stop")))
        stop_with(R_CONFIG, "%s: period_warn (%g) must be below period_stop (%g)", path,
                  num_of(cfg, "period_warn"), num_of(cfg, "period_stop"));
    {
        JV *w = json_get(cfg, "watchdog_s");
        if (w->type != J_NULL && !(is_num(w) && w->num > 0)) {
            json_repr(w, r, 200);
            stop_with(R_CONFIG, "%s: watchdog_s must be > 0 s or null, got %s", path, r);
        }
    }
    if (!(fabs(num_of(cfg, "initial_pitch_deg")) < num_of(cfg, "fall_limit_deg")))
        stop_with(R_CONFIG, "%s: initial_pitch_deg (%g) must lie inside the fall limit (%g)",
                  path, num_of(cfg, "initial_pitch_deg"), num_of(cfg, "fall_limit_deg"));
    {
        JV *g = json_get(cfg, "gyro_port");
        if (g->type != J_NULL && g->type != J_STR)
            stop_with(R_CONFIG, "%s: gyro_port must be a port such as in2, or null", path);
    }
    {
        const char *s = str_of(cfg, "stop_action");
        if (strcmp(s, "coast") && strcmp(s, "brake") && strcmp(s, "hold"))
            stop_with(R_CONFIG, "%s: stop_action must be coast, brake or hold", path);
    }
    {
        JV *g = json_get(cfg, "gyro_sign");
        if (!(g->type == J_NUM && (g->num == 1 || g->num == -1)))
            stop_with(R_CONFIG, "%s: gyro_sign must be 1 or -1", path);
    }
    {
        static const char *const PK[] = {"polarity", "left_polarity", "right_polarity"};
        for (k = 0; k < 3; k++) {
            JV *p = json_get(cfg, PK[k]);
            int ok = p->type == J_STR && (!strcmp(p->str, "normal")
                                          || !strcmp(p->str, "inversed"));
            if (!ok && !(k > 0 && p->type == J_NULL))
                stop_with(R_CONFIG, "%s: %s must be normal or inversed", path, PK[k]);
        }
    }
    {
        const char *s = str_of(cfg, "wheel_rate");
        if (strcmp(s, "speed") && strcmp(s, "difference"))
            stop_with(R_CONFIG, "%s: wheel_rate must be one of speed, difference", path);
    }
    {
        JV *d = json_get(cfg, "duration_s");
        if (d->type != J_NULL && !(is_num(d) && d->num > 0))
            stop_with(R_CONFIG, "%s: duration_s must be > 0 or null", path);
    }
    c->doc = cfg;
    c->left_motor = str_of(cfg, "left_motor");
    c->right_motor = str_of(cfg, "right_motor");
    c->gyro_port = str_of(cfg, "gyro_port");
    c->polarity = str_of(cfg, "polarity");
    c->left_polarity = str_of(cfg, "left_polarity");
    c->right_polarity = str_of(cfg, "right_polarity");
    c->stop_action = str_of(cfg, "stop_action");
    c->wheel_rate = str_of(cfg, "wheel_rate");
    c->log_dir = str_of(cfg, "log_dir");
#define N_(f) c->f = num_of(cfg, #f)
    N_(gyro_sign); N_(fall_limit_deg); N_(saturation_fall_s); N_(initial_pitch_deg);
    N_(calibration_s); N_(calibration_dt_s); N_(calibration_settle_s);
    N_(calibration_spread_deg_s); N_(calibration_attempts); N_(max_gyro_offset_deg_s);
    N_(gyro_drift_tau_s); N_(wheel_rate_window); N_(battery_refresh_s); N_(min_battery_v);
    N_(overrun_limit_s); N_(period_margin); N_(period_warn); N_(period_stop);
    N_(period_window_s); N_(timing_loops); N_(start_within_deg); N_(start_still_deg_s);
    N_(start_countdown_s); N_(start_wait_s); N_(live_every_s); N_(log_every);
#undef N_
    c->has_watchdog = json_get(cfg, "watchdog_s")->type != J_NULL;
    c->watchdog_s = c->has_watchdog ? num_of(cfg, "watchdog_s") : 0.0;
    c->has_duration = json_get(cfg, "duration_s")->type != J_NULL;
    c->duration_s = c->has_duration ? num_of(cfg, "duration_s") : 0.0;
}

static char *slurp(const char *path, int *err)
{
    FILE *f = fopen(path, "rb");
    char *buf;
    long n;
    if (f == NULL) {
        *err = errno;
        return NULL;
    }
    fseek(f, 0, SEEK_END);
    n = ftell(f);
    fseek(f, 0, SEEK_SET);
    buf = (char *)malloc((size_t)n + 1);
    if (buf == NULL || fread(buf, 1, (size_t)n, f) != (size_t)n) {
        *err = EIO;
        fclose(f);
        free(buf);
        return NULL;
    }
    buf[n] = 0;
    fclose(f);
    *err = 0;
    return buf;
}

/* DEFAULTS, then the JSON file at path (if it exists), then the command line's. */
static void load_config(const char *path, JV *overrides, Config *c)
{
    JV *cfg = json_new(J_OBJ);
    int k;
    if (path && exists(path)) {
        int e;
        char err[512];
        char *text = slurp(path, &e);
        if (text == NULL)
            stop_with(R_ERROR, "unexpected error: OSError: %s", strerr(e));
        cfg = json_parse(text, err, sizeof err);
        if (cfg == NULL)
            stop_with(R_CONFIG, "%s: not valid JSON (%s)", path, err);
        if (cfg->type != J_OBJ)
            stop_with(R_CONFIG, "%s: expected a JSON object", path);
    }
    for (k = 0; k < overrides->n; k++)
        json_set(cfg, overrides->keys[k], overrides->items[k]);
    check_config(cfg, path ? path : "config", c);
}

/* ------------------------------------------------------------------ table */

typedef struct {
    double lo, hi, step;
    int n;
} Axis;

typedef struct {
    int ng;                 /* 4 or 5 gains a cell */
    double k5;
    double period, vmax;
    int bilinear;
    Axis x3, x4;
    double *flat;           /* [x3][x4][gain] */
    char sha256[65];
    JV *doc;
} Table;

static void table_error(const char *source, const char *field, const char *fmt, ...)
{
    va_list ap;
    char msg[MSG];
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (source && field)
        stop_with(R_CONFIG, "%s: %s: %s", source, field, msg);
    else if (source || field)
        stop_with(R_CONFIG, "%s: %s", source ? source : field, msg);
    stop_with(R_CONFIG, "%s", msg);
}

static int is_number_value(const JV *v)
{
    return v != NULL && v->type == J_NUM;
}

static double tnumber(const JV *doc, const char *key, const char *source, int positive,
                      const char *prefix)
{
    JV *v = json_get(doc, key);
    char field[256], r[256];
    snprintf(field, sizeof field, "%s%s", prefix, key);
    if (!is_number_value(v) || !is_finite(v->num)) {
        json_repr(v, r, 200);
        table_error(source, field, "expected a finite number, got %s", r);
    }
    if (positive && !(v->num > 0)) {
        json_repr(v, r, 200);
        table_error(source, field, "must be > 0, got %s", r);
    }
    return v->num;
}

static void axis_of(const JV *spec, const char *name, const char *source, Axis *a)
{
    char field[64], prefix[64];
    double n, k0, lo, hi, step;
    snprintf(field, sizeof field, "grid.%s", name);
    snprintf(prefix, sizeof prefix, "grid.%s.", name);
    if (spec == NULL || spec->type != J_OBJ)
        table_error(source, field, "expected {\"lo\", \"hi\", \"step\"}");
    lo = tnumber(spec, "lo", source, 0, prefix);
    hi = tnumber(spec, "hi", source, 0, prefix);
    step = tnumber(spec, "step", source, 1, prefix);
    if (!(lo < hi))
        table_error(source, field, "lo (%g) must be below hi (%g)", lo, hi);
    n = (hi - lo) / step;
    if (fabs(n - rint(n)) > 1e-9 * (n > 1.0 ? n : 1.0))
        table_error(source, field, "step %g does not divide %g..%g", step, lo, hi);
    k0 = -lo / step;
    if (!(lo <= 0.0 && 0.0 <= hi) || fabs(k0 - rint(k0)) > 1e-9 * (fabs(k0) > 1.0 ? fabs(k0)
                                                                                  : 1.0))
        table_error(source, field, "the grid %g..%g (step %g) does not hold the upright (0); "
                    "this table cannot balance the robot", lo, hi, step);
    a->lo = lo;
    a->hi = hi;
    a->step = step;
    a->n = (int)rint(n) + 1;
}

static int axis_nearest(const Axis *a, double x)
{
    long k = (long)floor((x - a->lo) / a->step + 0.5);
    return k < 0 ? 0 : (k >= a->n ? a->n - 1 : (int)k);
}

static void axis_cell(const Axis *a, double x, int *i, double *f)
{
    double s = (x - a->lo) / a->step;
    s = s < 0.0 ? 0.0 : (s > a->n - 1.0 ? a->n - 1.0 : s);
    *i = (int)s;
    if (*i > a->n - 2)
        *i = a->n - 2;
    *f = s - *i;
}

static int is_gain_list(const JV *names, int ng)
{
    static const char *const G[] = {"K1", "K2", "K3", "K4", "K5"};
    int k;
    if (names == NULL || names->type != J_ARR || names->n != ng)
        return 0;
    for (k = 0; k < ng; k++)
        if (names->items[k]->type != J_STR || strcmp(names->items[k]->str, G[k]))
            return 0;
    return 1;
}

static void table_parse(const char *text, const char *source, Table *t)
{
    char err[512], r[256];
    JV *doc, *v, *grid, *rows;
    int i, j, k;
    Sha256 h;
    doc = json_parse(text, err, sizeof err);
    if (doc == NULL)
        table_error(source, NULL, "not valid JSON (%s)", err);
    v = json_get(doc, "format");
    if (doc->type != J_OBJ || v == NULL || v->type != J_STR || strcmp(v->str, "twrctl-lut"))
        table_error(source, NULL, "not a twrctl gain table (expected \"format\": "
                    "\"twrctl-lut\")");
    v = json_get(doc, "version");
    if (!(v != NULL && v->type == J_NUM && v->num == 1)) {
        json_repr(v, r, 200);
        table_error(source, "version", "version %s is not supported (this program reads 1)",
                    r);
    }
    v = json_get(doc, "system");
    if (!(v != NULL && v->type == J_STR && !strcmp(v->str, "twr"))) {
        json_repr(v, r, 200);
        table_error(source, "system", "the table is for system %s, this robot is a "
                    "two-wheeled robot (\"twr\")", r);
    }
    v = json_get(doc, "gains");
    if (is_gain_list(v, 4))
        t->ng = 4;
    else if (is_gain_list(v, 5))
        t->ng = 5;
    else
        table_error(source, "gains", "expected gains ['K1', 'K2', 'K3', 'K4'] (optionally "
                    "with K5)");
    t->k5 = 0.0;
    if (t->ng == 4)
        t->k5 = tnumber(doc, "K5", source, 0, "");
    t->period = tnumber(doc, "period_s", source, 1, "");
    t->vmax = tnumber(doc, "vmax", source, 1, "");
    v = json_get(doc, "lookup");
    if (v == NULL || (v->type == J_STR && !strcmp(v->str, "nearest")))
        t->bilinear = 0;
    else if (v->type == J_STR && !strcmp(v->str, "bilinear"))
        t->bilinear = 1;
    else {
        json_repr(v, r, 200);
        table_error(source, "lookup", "expected one of nearest, bilinear, got %s", r);
    }
    grid = json_get(doc, "grid");
    if (grid == NULL || grid->type != J_OBJ)
        table_error(source, "grid", "expected x3_deg and x4_deg_s axes");
    axis_of(json_get(grid, "x3_deg"), "x3_deg", source, &t->x3);
    axis_of(json_get(grid, "x4_deg_s"), "x4_deg_s", source, &t->x4);
    rows = json_get(doc, "table");
    if (rows == NULL || rows->type != J_ARR || rows->n != t->x3.n)
        table_error(source, "table", "expected %d x %d x %d numbers [x3][x4][gain] for the "
                    "grid", t->x3.n, t->x4.n, t->ng);
    t->flat = (double *)malloc(sizeof(double) * (size_t)t->x3.n * (size_t)t->x4.n
                               * (size_t)t->ng);
    if (t->flat == NULL)
        stop_with(R_ERROR, "unexpected error: MemoryError: the table");
    sha256_init(&h);
    for (i = 0; i < rows->n; i++) {
        JV *row = rows->items[i];
        if (row->type != J_ARR || row->n != t->x4.n)
            table_error(source, "table", "row %d: expected %d cells (grid x4_deg_s)", i,
                        t->x4.n);
        for (j = 0; j < row->n; j++) {
            JV *cell = row->items[j];
            int ok = cell->type == J_ARR && cell->n == t->ng;
            for (k = 0; ok && k < t->ng; k++)
                ok = cell->items[k]->type == J_NUM && is_finite(cell->items[k]->num);
            if (!ok)
                table_error(source, "table", "cell [%d][%d]: expected %d finite gains", i, j,
                            t->ng);
            for (k = 0; k < t->ng; k++) {
                double g = cell->items[k]->num;
                unsigned char le[8], *b = (unsigned char *)&g;
                int q;
                static const double one = 1.0;
                /* float64 little-endian (EABI doubles are little-endian words too) */
                int big = ((const unsigned char *)&one)[0] != 0;
                for (q = 0; q < 8; q++)
                    le[q] = big ? b[7 - q] : b[q];
                sha256_update(&h, le, 8);
                t->flat[((size_t)i * t->x4.n + j) * t->ng + k] = g;
            }
        }
    }
    sha256_hex(&h, t->sha256);
    v = json_get(doc, "sha256");
    if (!(v != NULL && v->type == J_STR && !strcmp(v->str, t->sha256))) {
        char want[32];
        if (v != NULL && v->type == J_STR)
            snprintf(want, 17, "%s", v->str);
        else
            json_repr(v, want, 17);
        table_error(source, "sha256", "checksum mismatch: the file says %s, its gains hash "
                    "to %.16s (corrupt or edited table)", want, t->sha256);
    }
    t->doc = doc;
}

static void table_load(const char *path, Table *t)
{
    int e;
    char *text = slurp(path, &e);
    if (text == NULL)
        table_error(path, NULL, "cannot read the table (%s)", strerr(e));
    table_parse(text, path, t);
}

/* K1..K5 at a pitch [deg] and pitch rate [deg/s], clamped to the grid. */
static void table_gains(const Table *t, double p, double r, double k[5])
{
    int g, ng = t->ng, n4 = t->x4.n;
    if (!t->bilinear) {
        const double *c = t->flat + ((size_t)axis_nearest(&t->x3, p) * n4
                                     + axis_nearest(&t->x4, r)) * ng;
        for (g = 0; g < ng; g++)
            k[g] = c[g];
    } else {
        int i, j, i1, j1;
        double a, b;
        const double *c00, *c01, *c10, *c11;
        axis_cell(&t->x3, p, &i, &a);
        axis_cell(&t->x4, r, &j, &b);
        i1 = t->x3.n > 1 ? i + 1 : i;
        j1 = n4 > 1 ? j + 1 : j;
        c00 = t->flat + ((size_t)i * n4 + j) * ng;
        c01 = t->flat + ((size_t)i * n4 + j1) * ng;
        c10 = t->flat + ((size_t)i1 * n4 + j) * ng;
        c11 = t->flat + ((size_t)i1 * n4 + j1) * ng;
        for (g = 0; g < ng; g++)
            k[g] = (1 - a) * ((1 - b) * c00[g] + b * c01[g])
                   + a * ((1 - b) * c10[g] + b * c11[g]);
    }
    if (ng == 4)
        k[4] = t->k5;
}

static const char *meta_str(const Table *t, const char *key, char *buf)
{
    JV *v = json_get(t->doc, key);
    if (v == NULL || v->type == J_NULL)
        return "None";
    if (v->type == J_STR)
        return v->str;
    json_repr(v, buf, 200);
    return buf;
}

static void dump_meta(FILE *out, const Table *t, const char *key)
{
    JV *v = json_get(t->doc, key);
    json_dump(out, v);
}

static void table_summary(FILE *out, const Table *t)
{
    fputs("{\"K5\": ", out);
    if (t->ng == 4)
        json_dump_num(out, t->k5);
    else
        fputs("null", out);
    fputs(", \"controller\": ", out);
    dump_meta(out, t, "controller");
    fprintf(out, ", \"gains\": %d, \"grid\": [[", t->ng);
    json_dump_num(out, t->x3.lo);
    fputs(", ", out);
    json_dump_num(out, t->x3.hi);
    fputs(", ", out);
    json_dump_num(out, t->x3.step);
    fputs("], [", out);
    json_dump_num(out, t->x4.lo);
    fputs(", ", out);
    json_dump_num(out, t->x4.hi);
    fputs(", ", out);
    json_dump_num(out, t->x4.step);
    fprintf(out, "]], \"lookup\": \"%s\", \"model\": ", t->bilinear ? "bilinear" : "nearest");
    dump_meta(out, t, "model");
    fputs(", \"period_s\": ", out);
    json_dump_num(out, t->period);
    fputs(", \"scenario\": ", out);
    dump_meta(out, t, "scenario");
    fprintf(out, ", \"sha256\": \"%s\", \"vmax\": ", t->sha256);
    json_dump_num(out, t->vmax);
    fputc('}', out);
}

/* ------------------------------------------------------------------ controller */

/* u = -(K1 x1 + K2 x2 + K3 x3 + K4 x4 + K5 x5) [V] on both motors (u = -K x) */
static double voltage(const double k[5], const double x[5])
{
    return -(k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + k[3] * x[3] + k[4] * x[4]);
}

/* motor duty cycle [%] for a voltage: PWM% = V * 100 / V_battery (thesis 6.6) */
static double duty_of(double u, double vbat)
{
    return clampd(u * 100.0 / vbat, 100.0);
}

#define MAXWIN 1024

/* x from gyro rate, mean encoder angle and tacho speed, with the measured dt: see
   controller.Estimator (the same arithmetic in the same order). */
typedef struct {
    double offset, sign, drift_tau;
    int by_speed, track;
    double x[5];
    double hist_t[MAXWIN + 1], hist_th[MAXWIN + 1];
    int hist_n, hist_head, hist_cap;
    int have_t, zero;       /* zero: the next update takes the wheels' zero */
    double t_prev, enc0;
} Estimator;

static void est_init(Estimator *e, double offset, double pitch0_deg, double sign,
                     int by_speed, int window, double drift_tau)
{
    memset(e, 0, sizeof *e);
    e->offset = offset;
    e->sign = sign;
    e->by_speed = by_speed;
    e->drift_tau = drift_tau;
    e->x[2] = pitch0_deg * DEG2RAD;
    e->hist_cap = window + 1 > MAXWIN + 1 ? MAXWIN + 1 : window + 1;
    e->zero = 1;
}

/* the motors start now: the next update zeroes the wheels (its encoder reading is the
   zero, so x1 = the pitch), x5 and the difference history; the rest goes on */
static void est_restart_wheels(Estimator *e)
{
    e->zero = 1;
}

static double *est_update(Estimator *e, double t, double rate_raw, double enc_deg,
                          double speed_deg_s, double *dt_out)
{
    double *x = e->x;
    double rate = (e->sign * (rate_raw - e->offset)) * DEG2RAD;
    double dt, theta;
    int first = !e->have_t, zero = e->zero;
    if (zero) { /* the wheels' zero (the first tick, and when the motors start) */
        e->zero = 0;
        e->enc0 = enc_deg;
        e->hist_n = e->hist_head = 0;
        x[4] = 0.0;
    }
    if (first) {
        dt = 0.0;
    } else {
        dt = t - e->t_prev;
        x[2] += rate * dt; /* the pitch, integrated as twrctl.sim.sampled does */
        if (e->track && e->drift_tau > 0.0) {
            double tau = e->drift_tau, err = x[2];
            x[2] -= 2.0 / tau * err * dt;
            e->offset += e->sign * ((err / (tau * tau)) * RAD2DEG) * dt;
        }
    }
    e->t_prev = t;
    e->have_t = 1;
    x[3] = rate;
    theta = (enc_deg - e->enc0) * DEG2RAD + x[2];
    if (!zero)
        x[4] += 0.5 * dt * (theta + x[0]); /* x5 = integral of theta (trapezoid) */
    {
        int pos;
        if (e->hist_n < e->hist_cap) {
            pos = (e->hist_head + e->hist_n) % e->hist_cap;
            e->hist_n++;
        } else {
            pos = e->hist_head;
            e->hist_head = (e->hist_head + 1) % e->hist_cap;
        }
        e->hist_t[pos] = t;
        e->hist_th[pos] = theta;
    }
    if (e->by_speed) {
        x[1] = speed_deg_s * DEG2RAD + rate;
    } else {
        double t_old = e->hist_t[e->hist_head], th_old = e->hist_th[e->hist_head];
        x[1] = t > t_old ? (theta - th_old) / (t - t_old) : 0.0;
    }
    x[0] = theta;
    *dt_out = dt;
    return x;
}

/* ------------------------------------------------------------------ clocks */

static int g_lock = -1;
static char g_lock_buf[256];
static size_t g_lock_have = 0;
static double g_lock_t = 0.0;

static double lock_ask(const char *msg)
{
    size_t n = strlen(msg), off = 0;
    char line[256];
    char *nl;
    ssize_t got;
    while (off < n) {
        ssize_t w = send(g_lock, msg + off, n - off, MSG_NOSIGNAL);
        if (w < 0 && errno == EINTR && again_after_eintr())
            continue;
        if (w <= 0)
            stop_with(R_ERROR, "lock-step simulator went away");
        off += (size_t)w;
    }
    while ((nl = (char *)memchr(g_lock_buf, '\n', g_lock_have)) == NULL) {
        if (g_lock_have >= sizeof g_lock_buf - 1)
            stop_with(R_ERROR, "lock-step simulator went away");
        got = recv(g_lock, g_lock_buf + g_lock_have, sizeof g_lock_buf - 1 - g_lock_have, 0);
        if (got < 0 && errno == EINTR && again_after_eintr())
            continue;
        if (got <= 0)
            stop_with(R_ERROR, "lock-step simulator went away");
        g_lock_have += (size_t)got;
    }
    n = (size_t)(nl - g_lock_buf);
    memcpy(line, g_lock_buf, n);
    line[n] = 0;
    memmove(g_lock_buf, nl + 1, g_lock_have - n - 1);
    g_lock_have -= n + 1;
    if (line[0] != 'T' || line[1] != ' ')
        stop_with(R_ERROR, "lock-step simulator went away");
    return strtod(line + 2, NULL);
}

static void lock_open(const char *path)
{
    struct sockaddr_un a;
    g_lock = socket(AF_UNIX, SOCK_STREAM, 0);
    memset(&a, 0, sizeof a);
    a.sun_family = AF_UNIX;
    strncpy(a.sun_path, path, sizeof a.sun_path - 1);
    if (g_lock < 0 || connect(g_lock, (struct sockaddr *)&a, sizeof a) != 0) {
        char buf[PATHN + 128];
        oserror(buf, sizeof buf, errno, path);
        stop_with(R_ERROR, "unexpected error: ConnectionError: %s", buf);
    }
    g_lock_t = lock_ask("H\n");
}

static double clock_now(void)
{
    double t;
    if (g_lock >= 0) {
        t = g_lock_t = lock_ask("N\n");
    } else {
        t = mono();
    }
    check_signal();
    return t;
}

static double clock_sleep_until(double t)
{
    double now;
    if (g_lock >= 0) {
        char msg[64];
        sprintf(msg, "S %.9f\n", t);
        now = g_lock_t = lock_ask(msg);
    } else {
        double d = t - mono();
        if (d > 0) {
            struct timespec ts;
            ts.tv_sec = (time_t)d;
            ts.tv_nsec = (long)((d - (double)ts.tv_sec) * 1e9);
            while (nanosleep(&ts, &ts) != 0 && errno == EINTR && again_after_eintr())
                ;
        }
        now = mono();
    }
    check_signal();
    return now;
}

/* ------------------------------------------------------------------ devices */

static char g_root[PATHN];

typedef struct {
    char path[PATHN], address[128], driver[128];
} DevEntry;

static int cmp_dev(const void *a, const void *b)
{
    const DevEntry *x = (const DevEntry *)a, *y = (const DevEntry *)b;
    int c = strcmp(x->address, y->address);
    return c ? c : strcmp(x->path, y->path);
}

static int list_devices(const char *kind, DevEntry *out, int max)
{
    char dir[PATHN];
    DIR *d;
    struct dirent *de;
    int n = 0;
    join(dir, g_root, kind);
    d = opendir(dir);
    if (d == NULL)
        return 0;
    while ((de = readdir(d)) != NULL && n < max) {
        char p[PATHN], f[PATHN];
        if (de->d_name[0] == '.')
            continue;
        join(p, dir, de->d_name);
        strcpy(out[n].path, p);
        join(f, p, "address");
        if (read_text(f, out[n].address, sizeof out[n].address) != 0)
            continue; /* a device unplugged while we scan */
        join(f, p, "driver_name");
        if (read_text(f, out[n].driver, sizeof out[n].driver) != 0)
            continue;
        strip(out[n].address);
        strip(out[n].driver);
        n++;
    }
    closedir(d);
    qsort(out, (size_t)n, sizeof(DevEntry), cmp_dev);
    return n;
}

/* outA matches ev3-ports:outA; a full address must match exactly */
static int port_matches(const char *address, const char *port)
{
    const char *last;
    if (!strcmp(address, port))
        return 1;
    if (strchr(port, ':'))
        return 0;
    last = strrchr(address, ':');
    return !strcmp(last ? last + 1 : address, port);
}

static void listing(const DevEntry *d, int n, char *buf, size_t len)
{
    int k;
    buf[0] = 0;
    for (k = 0; k < n; k++) {
        size_t used = strlen(buf);
        snprintf(buf + used, len - used, "%s%s on %s", k ? ", " : "", d[k].driver,
                 d[k].address);
    }
    if (!n)
        strncpy(buf, "none", len);
}

/* the one device of driver at port (NULL: the only one of that driver) */
static void find_device(const char *kind, const char *driver, const char *port,
                        const char *what, char *path_out)
{
    static DevEntry devs[64], cands[64];
    int n = list_devices(kind, devs, 64), m = 0, k;
    char all[MSG];
    for (k = 0; k < n; k++)
        if (!strcmp(devs[k].driver, driver))
            cands[m++] = devs[k];
    if (port != NULL) {
        int at = -1, q = 0;
        for (k = 0; k < n && at < 0; k++)
            if (port_matches(devs[k].address, port))
                at = k;
        if (at >= 0 && strcmp(devs[at].driver, driver)) {
            listing(devs, n, all, sizeof all);
            stop_with(R_DEVICE, "%s: expected %s on %s, found %s there (all: %s)", what,
                      driver, port, devs[at].driver, all);
        }
        for (k = 0; k < m; k++)
            if (port_matches(cands[k].address, port))
                cands[q++] = cands[k];
        m = q;
    }
    if (m == 0) {
        char dir[PATHN];
        join(dir, g_root, kind);
        listing(devs, n, all, sizeof all);
        stop_with(R_DEVICE, "%s: no %s found%s%s in %s (found: %s)", what, driver,
                  port ? " on " : "", port ? port : "", dir, all);
    }
    if (m > 1) {
        listing(cands, m, all, sizeof all);
        stop_with(R_DEVICE, "%s: %d devices of %s (%s); say which port to use", what, m,
                  driver, all);
    }
    strcpy(path_out, cands[0].path);
}

/* an attribute kept open for reading (seek + one read per call) */
static int open_reader(const char *path)
{
    int fd;
    while ((fd = open(path, O_RDONLY)) < 0 && errno == EINTR && again_after_eintr())
        ;
    if (fd < 0)
        device_oserror(errno, path);
    return fd;
}

/* an attribute kept open for writing ("wb": created and truncated) */
static int open_writer(const char *path)
{
    int fd;
    while ((fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0644)) < 0 && errno == EINTR
           && again_after_eintr())
        ;
    if (fd < 0)
        device_oserror(errno, path);
    return fd;
}

static long read_int(int fd, const char *path)
{
    char buf[65];
    ssize_t n;
    long v;
    for (;;) {
        if (lseek(fd, 0, SEEK_SET) < 0) {
            n = -1;
        } else {
            n = read(fd, buf, 64);
        }
        if (n < 0 && errno == EINTR && again_after_eintr())
            continue;
        break;
    }
    if (n < 0)
        device_oserror(errno, path);
    buf[n] = 0;
    if (!parse_int(buf, &v)) {
        /* Python: ValueError: invalid literal for int() with base 10: b'...' */
        char shown[160];
        size_t k, o = 0;
        for (k = 0; k < (size_t)n && o < sizeof shown - 5; k++) {
            if (buf[k] == '\n') {
                shown[o++] = '\\';
                shown[o++] = 'n';
            } else {
                shown[o++] = buf[k];
            }
        }
        shown[o] = 0;
        stop_with(R_ERROR, "unexpected error: ValueError: invalid literal for int() with "
                  "base 10: b'%s'", shown);
    }
    return v;
}

/* seek + truncate + write, as the Python Writer; 0 or an errno */
static int fd_write(int fd, const char *text)
{
    size_t n = strlen(text);
    ssize_t w;
    for (;;) {
        if (lseek(fd, 0, SEEK_SET) < 0 || ftruncate(fd, 0) != 0) {
            w = -1;
        } else {
            w = write(fd, text, n);
        }
        if (w < 0 && errno == EINTR && !g_in_stop && again_after_eintr())
            continue;
        if (w < 0 && errno == EINTR && g_in_stop)
            continue;
        break;
    }
    return w == (ssize_t)n ? 0 : (errno ? errno : EIO);
}

typedef struct {
    char path[PATHN], name[8], address[128], cmd[PATHN];
    int count_per_rot;
    int pos, speed, duty;   /* file descriptors, -1: not open */
    char last[32];
    int has_last;
} Motor;

static void motor_init(Motor *m, const char *path, const char *name)
{
    char f[PATHN], buf[64];
    long cpr;
    memset(m, 0, sizeof *m);
    m->pos = m->speed = m->duty = -1;
    strcpy(m->path, path);
    strcpy(m->name, name);
    join(f, path, "address");
    read_attr(f, m->address, sizeof m->address);
    join(f, path, "count_per_rot");
    read_attr(f, buf, sizeof buf);
    if (!parse_int(buf, &cpr))
        stop_with(R_ERROR, "unexpected error: ValueError: invalid literal for int() with "
                  "base 10: '%s'", buf);
    m->count_per_rot = (int)cpr;
    join(m->cmd, path, "command");
}

static void duty_write(Motor *m, const char *text)
{
    int e;
    char f[PATHN];
    if (m->has_last && !strcmp(text, m->last))
        return;
    e = fd_write(m->duty, text);
    if (e) {
        join(f, m->path, "duty_cycle_sp");
        device_oserror(e, f);
    }
    strncpy(m->last, text, sizeof m->last - 1);
    m->has_last = 1;
}

/* reset (whatever a crashed run left: run-direct at its last duty), then set up */
static void motor_setup(Motor *m, const char *polarity, const char *stop_action)
{
    char f[PATHN];
    write_attr(m->cmd, "reset");
    join(f, m->path, "polarity");
    write_attr(f, polarity);
    join(f, m->path, "stop_action");
    write_attr(f, stop_action);
    join(f, m->path, "position");
    m->pos = open_reader(f);
    join(f, m->path, "speed");
    m->speed = open_reader(f);
    join(f, m->path, "duty_cycle_sp");
    m->duty = open_writer(f);
    duty_write(m, "0");
    write_attr(m->cmd, "stop");
}

static double motor_position_deg(Motor *m)
{
    char f[PATHN];
    join(f, m->path, "position");
    return read_int(m->pos, f) * 360.0 / m->count_per_rot;
}

/* tacho speed relative to the body (the driver's estimate, counts/s) */
static double motor_speed_deg_s(Motor *m)
{
    char f[PATHN];
    join(f, m->path, "speed");
    return read_int(m->speed, f) * 360.0 / m->count_per_rot;
}

static void motor_run_direct(Motor *m)
{
    duty_write(m, "0");
    write_attr(m->cmd, "run-direct");
}

static void motor_duty(Motor *m, long percent, int force)
{
    char text[32];
    if (force)
        m->has_last = 0;
    sprintf(text, "%ld", percent);
    duty_write(m, text);
}

/* zero the duty cycle and send stop; safe at any time; problems appended to probs */
static void motor_stop(Motor *m, char *probs, size_t len)
{
    char f[PATHN], e[PATHN + 200];
    int err;
    if (m->duty >= 0) {
        m->has_last = 0;
        err = fd_write(m->duty, "0");
        if (err) {
            join(f, m->path, "duty_cycle_sp");
            oserror(e, sizeof e, err, f);
            snprintf(probs + strlen(probs), len - strlen(probs), "%s%s motor: %s",
                     probs[0] ? "\n" : "", m->name, e);
        } else {
            strcpy(m->last, "0");
            m->has_last = 1;
        }
    }
    if (write_text(m->cmd, "stop") != 0) {
        oserror(e, sizeof e, errno, m->cmd);
        snprintf(probs + strlen(probs), len - strlen(probs), "%s%s motor: %s",
                 probs[0] ? "\n" : "", m->name, e);
    }
}

static void motor_close(Motor *m)
{
    if (m->pos >= 0)
        close(m->pos);
    if (m->speed >= 0)
        close(m->speed);
    if (m->duty >= 0)
        close(m->duty);
    m->pos = m->speed = m->duty = -1;
}

typedef struct {
    char address[128], value_path[PATHN];
    double scale;
    int value;
} Gyro;

static void gyro_init(Gyro *g, const char *path)
{
    char f[PATHN], modes[1024], mode[128], dec[64], *w;
    int ok = 0;
    long d;
    g->value = -1;
    join(f, path, "address");
    read_attr(f, g->address, sizeof g->address);
    join(f, path, "modes");
    read_attr(f, modes, sizeof modes);
    {
        char copy[1024];
        strcpy(copy, modes);
        for (w = strtok(copy, " \t\n"); w; w = strtok(NULL, " \t\n"))
            ok |= !strcmp(w, GYRO_RATE);
    }
    if (!ok) {
        /* Python joins the split modes with single spaces */
        char joined[1024];
        joined[0] = 0;
        for (w = strtok(modes, " \t\n"); w; w = strtok(NULL, " \t\n")) {
            if (joined[0])
                strcat(joined, " ");
            strcat(joined, w);
        }
        stop_with(R_DEVICE, "gyro on %s offers modes %s, not %s", g->address, joined,
                  GYRO_RATE);
    }
    join(f, path, "mode");
    read_attr(f, mode, sizeof mode);
    if (strcmp(mode, GYRO_RATE))
        write_attr(f, GYRO_RATE); /* slow on UART sensors: once, before the loop */
    join(f, path, "decimals");
    read_attr(f, dec, sizeof dec);
    if (!parse_int(dec, &d))
        stop_with(R_ERROR, "unexpected error: ValueError: invalid literal for int() with "
                  "base 10: '%s'", dec);
    g->scale = pow(10.0, (double)-d);
    join(g->value_path, path, "value0");
    g->value = open_reader(g->value_path);
}

static double gyro_rate(Gyro *g)
{
    return read_int(g->value, g->value_path) * g->scale;
}

typedef struct {
    char path[PATHN], v_path[PATHN];
    int v;
} Battery;

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* the entries of a folder (not the hidden ones), sorted by name (as sorted(glob)) */
static int sorted_names(const char *dir, char names[64][256], char *order[64])
{
    DIR *d = opendir(dir);
    struct dirent *de;
    int n = 0;
    if (d != NULL) {
        while ((de = readdir(d)) != NULL && n < 64) {
            if (de->d_name[0] == '.')
                continue;
            snprintf(names[n], sizeof names[n], "%s", de->d_name);
            order[n] = names[n];
            n++;
        }
        closedir(d);
    }
    qsort(order, (size_t)n, sizeof(char *), cmp_str);
    return n;
}

static void battery_init(Battery *b)
{
    char base[PATHN], found[MSG];
    static char names[64][256];
    char *order[64];
    int n, k;
    b->v = -1;
    join(base, g_root, "power_supply");
    found[0] = 0;
    n = sorted_names(base, names, order);
    for (k = 0; k < n; k++) {
        char p[PATHN], f[PATHN], kind[128];
        join(p, base, order[k]);
        join(f, p, "type");
        if (read_text(f, kind, sizeof kind) != 0)
            strcpy(kind, "?");
        strip(kind);
        snprintf(found + strlen(found), sizeof found - strlen(found), "%s%s (%s)",
                 found[0] ? ", " : "", order[k], kind);
        join(f, p, "voltage_now");
        if (!strcmp(kind, "Battery") && exists(f)) {
            strcpy(b->path, p);
            strcpy(b->v_path, f);
            b->v = open_reader(f);
            return;
        }
    }
    stop_with(R_DEVICE, "battery: no power supply of type Battery with voltage_now in %s "
              "(found: %s)", base, found[0] ? found : "none");
}

static double battery_volts(Battery *b)
{
    return read_int(b->v, b->v_path) * 1e-6;
}

/* its own handles on the motors' duty and command files, for the watchdog thread */
typedef struct {
    int duty[2], cmd[2];
} Stopper;

static void stopper_stop(Stopper *s)
{
    int k;
    for (k = 0; k < 2; k++) {
        if (s->duty[k] >= 0)
            fd_write(s->duty[k], "0");
        if (s->cmd[k] >= 0)
            fd_write(s->cmd[k], "stop");
    }
}

/* ------------------------------------------------------------------ cue */

typedef struct {
    char green[8][PATHN], red[8][PATHN];
    int ng, nr;
    char beeper[PATHN];
    int has_beeper;
} Cue;

/* what the person sees and hears in each state (ev3io.Cue.STATES): LED colour, blink,
   tone [Hz], tone [ms]; "fault" repeats its tone exit-code times */
typedef struct {
    const char *name, *colour;
    int blink, hz, ms;
} CueState;

static const CueState STATES[] = {
    {"calibrating", "red", 0, 440, 100}, {"waiting", "amber", 0, 660, 150},
    {"countdown", "amber", 0, 880, 60}, {"balancing", "green", 0, 1320, 200},
    {"ended", "off", 0, 660, 100}, {"fault", "red", 1, 220, 150}};
#define BLINK_MS 250

/* a program on PATH (then /usr/bin, /bin), as ev3io._which */
static int which(const char *name, char *out)
{
    const char *path = getenv("PATH");
    char dirs[4 * PATHN], *d;
    snprintf(dirs, sizeof dirs, "%s:/usr/bin:/bin", path ? path : "");
    for (d = strtok(dirs, ":"); d != NULL; d = strtok(NULL, ":")) {
        struct stat st;
        char p[PATHN];
        if (!d[0])
            continue;
        join(p, d, name);
        if (stat(p, &st) == 0 && S_ISREG(st.st_mode) && access(p, X_OK) == 0) {
            strcpy(out, p);
            return 1;
        }
    }
    return 0;
}

static void cue_init(Cue *c)
{
    char base[PATHN];
    static char names[64][256];
    char *order[64];
    int n, k;
    c->ng = c->nr = 0;
    join(base, g_root, "leds");
    n = sorted_names(base, names, order);
    for (k = 0; k < n; k++) {
        char p[PATHN], f[PATHN];
        join(p, base, order[k]);
        join(f, p, "brightness");
        if (!exists(f))
            continue;
        if (strstr(order[k], ":green:") && c->ng < 8)
            strcpy(c->green[c->ng++], p);
        if (strstr(order[k], ":red:") && c->nr < 8)
            strcpy(c->red[c->nr++], p);
    }
    c->has_beeper = which("beep", c->beeper);
}

/* one LED on (its max_brightness) or off; blinking by the timer trigger (ev3io._led) */
static int led_set(const char *p, int on, int blink)
{
    char f[PATHN], mx[64], ms[16];
    join(f, p, "max_brightness");
    if (!exists(f))
        strcpy(mx, "255");
    else if (read_text(f, mx, sizeof mx) != 0)
        return -1;
    strip(mx);
    join(f, p, "trigger");
    if (exists(f)) {
        if (write_text(f, blink ? "timer" : "none") != 0)
            return -1;
        if (blink) {
            static const char *const DELAYS[] = {"delay_on", "delay_off"};
            int k;
            sprintf(ms, "%d", BLINK_MS);
            for (k = 0; k < 2; k++) {
                join(f, p, DELAYS[k]);
                if (exists(f) && write_text(f, ms) != 0)
                    return -1;
            }
        }
    }
    join(f, p, "brightness");
    return write_text(f, on ? mx : "0");
}

static void cue_led(Cue *c, const char *colour, int blink)
{
    int g = !strcmp(colour, "green") || !strcmp(colour, "amber");
    int r = !strcmp(colour, "red") || !strcmp(colour, "amber");
    int pass, k;
    for (pass = 0; pass < 2; pass++) {
        int n = pass ? c->nr : c->ng, on = pass ? r : g;
        for (k = 0; k < n; k++)
            led_set(pass ? c->red[k] : c->green[k], on, blink && on);
    }
}

static pid_t g_last_tone = 0; /* the last tone's process (the end waits a moment for it) */

static void cue_tone(Cue *c, int hz, int ms, int repeat)
{
    pid_t pid;
    char f[32], l[32], rr[32];
    if (!c->has_beeper)
        return;
    sprintf(f, "%d", hz);
    sprintf(l, "%d", ms);
    sprintf(rr, "%d", repeat);
    pid = fork();
    if (pid == 0) {
        int null = open("/dev/null", O_RDWR);
        if (null >= 0) {
            dup2(null, 0);
            dup2(null, 1);
            dup2(null, 2);
        }
        if (repeat > 1)
            execl(c->beeper, c->beeper, "-f", f, "-l", l, "-r", rr, "-d", l, (char *)NULL);
        else
            execl(c->beeper, c->beeper, "-f", f, "-l", l, (char *)NULL);
        _exit(127);
    }
    if (pid < 0)
        c->has_beeper = 0;
    else
        g_last_tone = pid;
}

/* show a state of STATES (code: the exit code a fault's tones count) */
static void cue_state(Cue *c, const char *name, int code)
{
    int k;
    for (k = 0; k < (int)(sizeof STATES / sizeof STATES[0]); k++) {
        const CueState *st = &STATES[k];
        if (strcmp(st->name, name))
            continue;
        cue_led(c, st->colour, st->blink);
        cue_tone(c, st->hz, st->ms, !strcmp(name, "fault") ? (code > 1 ? code : 1) : 1);
        return;
    }
}

/* a line for the person at the computer (stdout: SSH with brickrun -r) */
static void cue_show(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stdout, fmt, ap);
    va_end(ap);
    fputc('\n', stdout);
    fflush(stdout);
}

/* ------------------------------------------------------------------ devices together */

typedef struct {
    Motor m[2];
    int nmotors;
    Gyro gyro;
    int have_gyro;
    Battery battery;
    int have_battery;
    Stopper stopper;
    int have_stopper;
    double offset;
    int by_speed;
} Devices;

static void devices_open(Devices *d, const Config *c)
{
    char left[PATHN], right[PATHN], gyro[PATHN];
    int k;
    const char *pol[2];
    d->nmotors = 0;
    d->have_gyro = d->have_battery = d->have_stopper = 0;
    d->stopper.duty[0] = d->stopper.duty[1] = d->stopper.cmd[0] = d->stopper.cmd[1] = -1;
    find_device("tacho-motor", LARGE_MOTOR, c->left_motor, "left motor", left);
    find_device("tacho-motor", LARGE_MOTOR, c->right_motor, "right motor", right);
    find_device("lego-sensor", GYRO_DRIVER, c->gyro_port, "gyro", gyro);
    battery_init(&d->battery);
    d->have_battery = 1;
    gyro_init(&d->gyro, gyro);
    d->have_gyro = 1;
    motor_init(&d->m[0], left, "left");
    motor_init(&d->m[1], right, "right");
    d->nmotors = 2;
    pol[0] = c->left_polarity ? c->left_polarity : c->polarity;
    pol[1] = c->right_polarity ? c->right_polarity : c->polarity;
    for (k = 0; k < 2; k++) /* reset first: a killed run may have left them driving */
        motor_setup(&d->m[k], pol[k], c->stop_action);
    for (k = 0; k < 2; k++) {
        char f[PATHN];
        join(f, d->m[k].path, "duty_cycle_sp");
        d->stopper.duty[k] = open_writer(f);
        join(f, d->m[k].path, "command");
        d->stopper.cmd[k] = open_writer(f);
    }
    d->have_stopper = 1;
}

static double encoders_deg(Devices *d)
{
    double a = motor_position_deg(&d->m[0]);
    double b = motor_position_deg(&d->m[1]);
    return 0.5 * (a + b);
}

static double speed_deg_s(Devices *d)
{
    double a, b;
    if (!d->by_speed)
        return 0.0;
    a = motor_speed_deg_s(&d->m[0]);
    b = motor_speed_deg_s(&d->m[1]);
    return 0.5 * (a + b);
}

static void devices_stop(Devices *d, char *probs, size_t len)
{
    int k;
    for (k = 0; k < d->nmotors; k++)
        motor_stop(&d->m[k], probs, len);
}

static void devices_close(Devices *d)
{
    int k;
    for (k = 0; k < d->nmotors; k++)
        motor_close(&d->m[k]);
    if (d->have_gyro && d->gyro.value >= 0)
        close(d->gyro.value);
    if (d->have_battery && d->battery.v >= 0)
        close(d->battery.v);
    if (d->have_stopper)
        for (k = 0; k < 2; k++) {
            if (d->stopper.duty[k] >= 0)
                close(d->stopper.duty[k]);
            if (d->stopper.cmd[k] >= 0)
                close(d->stopper.cmd[k]);
        }
}

/* ------------------------------------------------------------------ log */

static const char *const COLUMNS =
    "t,dt,late,busy,pitch_deg,rate_deg_s,wheel_deg,wheel_rate_deg_s,x5,u_v,duty,battery_v,"
    "gyro_raw,gyro_offset,body";

typedef struct {
    FILE *fh;
    char path[PATHN];
} Log;

static void makedirs(const char *path)
{
    char p[PATHN];
    size_t k;
    strncpy(p, path, PATHN - 1);
    p[PATHN - 1] = 0;
    for (k = 1; p[k]; k++) {
        if (p[k] == '/') {
            p[k] = 0;
            if (!is_dir(p) && mkdir(p, 0777) != 0 && errno != EEXIST) {
                char buf[PATHN + 128];
                oserror(buf, sizeof buf, errno, p);
                stop_with(R_ERROR, "unexpected error: OSError: %s", buf);
            }
            p[k] = '/';
        }
    }
    if (!is_dir(p) && mkdir(p, 0777) != 0 && errno != EEXIST) {
        char buf[PATHN + 128];
        oserror(buf, sizeof buf, errno, p);
        stop_with(R_ERROR, "unexpected error: OSError: %s", buf);
    }
}

/* CSV of every loop: "# twrctl-ev3-log 1 {header json}", column names, rows, "# stop" */
static void log_open(Log *l, const char *folder, const JV *header)
{
    char stamp[32], tmp[PATHN], latest[PATHN], name[128];
    time_t now = time(NULL);
    struct tm tmv;
    if (!is_dir(folder))
        makedirs(folder);
    localtime_r(&now, &tmv);
    strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", &tmv);
    snprintf(name, sizeof name, "run-%s-%d.csv", stamp, (int)getpid());
    join(l->path, folder, name);
    l->fh = fopen(l->path, "w");
    if (l->fh == NULL) {
        char buf[PATHN + 128];
        oserror(buf, sizeof buf, errno, l->path);
        stop_with(R_ERROR, "unexpected error: OSError: %s", buf);
    }
    fprintf(l->fh, "# twrctl-ev3-log %d ", LOG_FORMAT);
    json_dump(l->fh, header);
    fprintf(l->fh, "\n%s\n", COLUMNS);
    snprintf(name, sizeof name, ".latest.%d", (int)getpid());
    join(tmp, folder, name);
    join(latest, folder, "latest");
    unlink(tmp);
    if (symlink(strrchr(l->path, '/') + 1, tmp) != 0 || rename(tmp, latest) != 0) {
        char buf[PATHN + 128];
        oserror(buf, sizeof buf, errno, tmp);
        stop_with(R_ERROR, "unexpected error: OSError: %s", buf);
    }
}

#define ROW_FORMAT "%.6f,%.6f,%.6f,%.6f,%.4f,%.4f,%.4f,%.4f,%.6g,%.4f,%d,%.3f,%.6g,%.4f,%.6f\n"
#define ROW_ARGS(v) v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], (int)v[10], \
                    v[11], v[12], v[13], v[14]

static void log_row(Log *l, const double v[15])
{
    fprintf(l->fh, ROW_FORMAT, ROW_ARGS(v));
}

/* the waiting loop's row: formatted as the log's, then dropped (timed as it will run) */
static char g_null_row[512];

static void null_row(const double v[15])
{
    snprintf(g_null_row, sizeof g_null_row, ROW_FORMAT, ROW_ARGS(v));
}

static void log_note(Log *l, double t, double mean, double off, const char *msg)
{
    JV *doc = json_new(J_OBJ);
    json_set(doc, "t", json_num(t));
    json_set(doc, "mean_period_s", json_num(mean));
    json_set(doc, "off", json_num(off));
    json_set(doc, "warn", json_strv(msg));
    fputs("# note ", l->fh);
    json_dump(l->fh, doc);
    fputc('\n', l->fh);
}

/* ------------------------------------------------------------------ one at a time */

/* whether pid is alive and is this program, either runtime (its cmdline names it) */
static int is_controller(long pid)
{
    char path[64], buf[8192];
    int fd;
    ssize_t n;
    size_t k = 0;
    sprintf(path, "/proc/%ld/cmdline", pid);
    fd = open(path, O_RDONLY);
    if (fd < 0)
        return 0;
    n = read(fd, buf, sizeof buf - 1);
    close(fd);
    if (n <= 0)
        return 0;
    buf[n] = 0;
    while (k < (size_t)n) {
        const char *a = buf + k, *base = strrchr(a, '/');
        base = base ? base + 1 : a;
        if (!strcmp(base, "twrbalance.py") || !strcmp(base, "twrbalance"))
            return 1;
        k += strlen(a) + 1;
    }
    return 0;
}

static void pidfile_take(const char *folder, char *path)
{
    char buf[64];
    long pid = 0;
    FILE *f;
    if (!is_dir(folder))
        makedirs(folder);
    join(path, folder, "twrbalance.pid");
    if (read_text(path, buf, sizeof buf) == 0) {
        strip(buf);
        if (!buf[0] || !parse_int(buf, &pid))
            pid = 0;
    }
    if (pid && pid != (long)getpid() && is_controller(pid))
        stop_with(R_BUSY, "another twrbalance is running (pid %ld); stop it first", pid);
    if (pid && pid != (long)getpid())
        say("a stale pid file (pid %ld is not a twrbalance): the last run was killed, e.g. "
            "by the brick's stop button", pid);
    f = fopen(path, "w");
    if (f == NULL) {
        char e[PATHN + 128];
        oserror(e, sizeof e, errno, path);
        stop_with(R_ERROR, "unexpected error: OSError: %s", e);
    }
    fprintf(f, "%d\n", (int)getpid());
    fclose(f);
}

/* ------------------------------------------------------------------ watchdog */

/* A thread that stops the motors when the loop stops beating or the host goes quiet
   (see twrbalance.py's Watchdog): armed, no beat for limit s means the loop is blocked;
   it writes duty 0 and stop through its own file handles, then interrupts the main
   thread (SIGALRM breaks a blocking call) with the reason; if the main thread still does
   not return it ends the process. With a heartbeat, every line the host sends on stdin
   counts as a sign of life; silence for heartbeat s, or end of input, is a lost link. */
typedef struct {
    volatile int armed, done;
    volatile unsigned long beats; /* the loop's count; a word, written by the loop only */
    double limit, heartbeat;
    int has_heartbeat;
    Stopper *stopper;
    pthread_t thread, main;
    int started;
} Watchdog;

static Watchdog g_wd;

static void wd_beat(void)
{
    g_wd.beats++;
}

static void nap(double s)
{
    struct timespec ts;
    ts.tv_sec = (time_t)s;
    ts.tv_nsec = (long)((s - (double)ts.tv_sec) * 1e9);
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR)
        ;
}

static void *wd_run(void *arg)
{
    double host_t = mono(), seen_t = mono();
    unsigned long seen = g_wd.beats;
    int was_armed = 0, eof = 0;
    (void)arg;
    while (!g_wd.done) {
        double wait = !g_wd.armed ? 0.05 : (0.01 < g_wd.limit / 10.0 ? 0.01
                                                                      : g_wd.limit / 10.0);
        double now, gap;
        int why = -1;
        if (g_wd.has_heartbeat && !eof) {
            struct pollfd p;
            p.fd = 0;
            p.events = POLLIN;
            p.revents = 0;
            if (poll(&p, 1, (int)(wait * 1000.0 + 0.5)) > 0) {
                char buf[4096];
                ssize_t n = read(0, buf, sizeof buf);
                if (n > 0)
                    host_t = mono();
                else if (n == 0 || (errno != EINTR && errno != EAGAIN))
                    eof = 1; /* end of input: the host is gone */
            }
        } else {
            nap(wait);
        }
        now = mono();
        if (g_wd.armed && !was_armed) {
            was_armed = 1;
            seen_t = now;
            seen = g_wd.beats;
        }
        if (g_wd.beats != seen) {
            seen = g_wd.beats;
            seen_t = now;
        }
        if (g_wd.has_heartbeat && (eof || now - host_t > g_wd.heartbeat)) {
            gap = now - host_t;
            g_fired_out.reason = R_LOST;
            if (eof)
                snprintf(g_fired_out.msg, MSG, "lost the host: its connection closed; motors "
                         "stopped");
            else
                snprintf(g_fired_out.msg, MSG, "lost the host: no word from it for %.1f s "
                         "(limit %g s); motors stopped", gap, g_wd.heartbeat);
            why = R_LOST;
        } else if (g_wd.armed && now - seen_t > g_wd.limit) {
            g_fired_out.reason = R_OVERRUN;
            snprintf(g_fired_out.msg, MSG, "the control loop was blocked for %.2f s (a stuck "
                     "read?): the watchdog stopped the motors (limit %g s)", now - seen_t,
                     g_wd.limit);
            why = R_OVERRUN;
        }
        if (why < 0 || g_wd.done)
            continue;
        if (g_wd.armed && g_wd.stopper != NULL)
            stopper_stop(g_wd.stopper);
        g_fired = 1;
        pthread_kill(g_wd.main, SIGALRM);
        {
            double grace = mono() + 2.0 + 2 * (g_wd.armed ? g_wd.limit : 0.0);
            while (!g_wd.done && mono() < grace)
                nap(0.01);
        }
        if (!g_wd.done) { /* the main thread is stuck for good: the motors are off */
            if (g_wd.armed && g_wd.stopper != NULL)
                stopper_stop(g_wd.stopper);
            say("%s; the main loop did not return, exiting", g_fired_out.msg);
            _exit(EXIT_CODE[g_fired_out.reason]);
        }
        return NULL;
    }
    return NULL;
}

static void wd_start(int has_heartbeat, double heartbeat)
{
    sigset_t all, old;
    memset(&g_wd, 0, sizeof g_wd);
    g_wd.has_heartbeat = has_heartbeat;
    g_wd.heartbeat = heartbeat;
    g_wd.main = pthread_self();
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old); /* signals go to the main thread */
    g_wd.started = pthread_create(&g_wd.thread, NULL, wd_run, NULL) == 0;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (!g_wd.started)
        stop_with(R_ERROR, "unexpected error: RuntimeError: cannot start the watchdog");
}

static void wd_arm(Stopper *s, double limit)
{
    g_wd.stopper = s;
    g_wd.limit = limit;
    wd_beat();
    g_wd.armed = 1;
}

static void wd_close(void)
{
    g_wd.done = 1;
}

/* ------------------------------------------------------------------ phases */

/* Mean still reading of the gyro [deg/s]; refuse if the robot moves. */
static void calibrate(Gyro *g, const Config *c, double *mean_out, double *spread_out)
{
    double dt = c->calibration_dt_s, t, end, spread = 0.0;
    long n = round_even(c->calibration_s / dt), k;
    int attempt, attempts = (int)c->calibration_attempts;
    double *samples;
    if (n < 10)
        n = 10;
    t = clock_now();
    end = t + c->calibration_settle_s;
    while (t < end) { /* the sensor settles after the mode change */
        gyro_rate(g);
        t = clock_sleep_until(t + dt);
    }
    samples = (double *)malloc(sizeof(double) * (size_t)n);
    if (samples == NULL)
        stop_with(R_ERROR, "unexpected error: MemoryError");
    for (attempt = 0; attempt < attempts; attempt++) {
        double lo, hi, sum = 0.0, mean;
        for (k = 0; k < n; k++) {
            samples[k] = gyro_rate(g);
            t = clock_sleep_until(t + dt);
        }
        lo = hi = samples[0];
        for (k = 0; k < n; k++) {
            lo = samples[k] < lo ? samples[k] : lo;
            hi = samples[k] > hi ? samples[k] : hi;
            sum += samples[k];
        }
        spread = hi - lo;
        mean = sum / n;
        if (spread <= c->calibration_spread_deg_s) {
            if (fabs(mean) > c->max_gyro_offset_deg_s)
                stop_with(R_CALIBRATION, "gyro reads %.1f deg/s at rest (limit %g): it was "
                          "moved at power-up; unplug and replug it while still", mean,
                          c->max_gyro_offset_deg_s);
            free(samples);
            *mean_out = mean;
            *spread_out = spread;
            return;
        }
        say("gyro calibration %d: the robot moved (rate varied by %.1f deg/s, limit %g); "
            "hold it still", attempt + 1, spread, c->calibration_spread_deg_s);
    }
    stop_with(R_CALIBRATION, "the robot was not still while calibrating the gyro (rate "
              "varied by %.1f deg/s, limit %g deg/s): not starting; hold it still at %g deg "
              "and try again", spread, c->calibration_spread_deg_s, c->initial_pitch_deg);
}

typedef struct {
    double *x, dt, pitch, rate, u, raw;
    long d;
} LoopIO;

/* one loop's reads and arithmetic (twrbalance.py's _loop_io) */
static void loop_io(Devices *dev, const Table *t, Estimator *est, double vbat, double vmax,
                    double now, LoopIO *o)
{
    double k[5] = {0.0, 0.0, 0.0, 0.0, 0.0}, enc, spd;
    o->raw = gyro_rate(&dev->gyro);
    enc = encoders_deg(dev);
    spd = speed_deg_s(dev);
    o->x = est_update(est, now, o->raw, enc, spd, &o->dt);
    o->pitch = o->x[2] * RAD2DEG;
    o->rate = o->x[3] * RAD2DEG;
    table_gains(t, o->pitch, o->rate, k);
    o->u = clampd(voltage(k, o->x), vmax);
    o->d = round_even(duty_of(o->u, vbat));
}

/* the shortest period (whole ms) a loop of mean cost [s] holds with margin */
static int holdable_ms(double cost, double margin)
{
    return (int)ceil(cost * margin * 1e3 - 1e-9);
}

static void rebuild_hint(const Table *t, int ms, char *buf, size_t n)
{
    JV *s = json_get(t->doc, "scenario");
    char r[256];
    const char *scen = "your scenario";
    if (s != NULL && s->type == J_STR && s->str[0])
        scen = s->str;
    else if (s != NULL && s->type != J_NULL && !(s->type == J_FALSE)
             && !(s->type == J_NUM && s->num == 0)) {
        json_repr(s, r, 200);
        scen = r;
    }
    snprintf(buf, n, "rebuild the table for %d ms or more: twrctl deploy ev3 SCENARIO.yaml "
             "--set \"implementation.period=%d ms\" (scenario: %s)", ms, ms, scen);
}

static void wait_for_start(const Table *t, Devices *dev, const Config *c, Estimator *est,
                           Cue *cue, double *cost_out, double *period_out)
{
    double period = t->period, vbat = battery_volts(&dev->battery);
    double within = c->start_within_deg, still = c->start_still_deg_s;
    double countdown = c->start_countdown_s, tt, t_end, deadline, since = 0.0;
    double t_first, t_live, t_bat, t0, cost, woke, sum, busy, body = 0.0, late = 0.0;
    double refresh = c->battery_refresh_s, row[15];
    int has_since = 0, shown = 0, has_shown = 0;
    long need = (long)c->timing_loops, keep = need > 10 ? need : 10, count = 0, n, k;
    double *costs = (double *)malloc(sizeof(double) * (size_t)keep);
    LoopIO io;
    char hint[512];
    if (costs == NULL)
        stop_with(R_ERROR, "unexpected error: MemoryError");
    motor_run_direct(&dev->m[0]); /* duty 0 first: run-direct acts on duty_cycle_sp at once */
    motor_run_direct(&dev->m[1]);
    cue_state(cue, "waiting", 0);
    cue_show("calibrated: hold the robot upright (within %g deg) and still; the motors start "
             "after a %g s countdown", within, countdown);
    tt = clock_now();
    t_end = tt + c->start_wait_s;
    deadline = tt;
    t_first = t_live = t_bat = t0 = tt;
    for (;;) {
        wd_beat();
        loop_io(dev, t, est, vbat, t->vmax, tt, &io);
        motor_duty(&dev->m[0], 0, 1); /* as the running loop writes a new duty */
        motor_duty(&dev->m[1], 0, 1);
        busy = clock_now() - tt;
        row[0] = tt - t0; row[1] = io.dt; row[2] = late; row[3] = busy;
        row[4] = io.pitch; row[5] = io.rate; row[6] = io.x[0] * RAD2DEG;
        row[7] = io.x[1] * RAD2DEG; row[8] = io.x[4]; row[9] = io.u; row[10] = 0.0;
        row[11] = vbat; row[12] = io.raw; row[13] = est->offset; row[14] = body;
        null_row(row);
        if (tt - t_bat >= refresh) {
            vbat = 0.8 * vbat + 0.2 * battery_volts(&dev->battery);
            t_bat = tt;
        }
        if (fabs(io.pitch) <= within && fabs(io.rate) <= still) {
            double left_s;
            int cnt;
            if (!has_since) {
                since = tt;
                has_since = 1;
            }
            left_s = countdown - (tt - since);
            cnt = left_s > 0 ? (int)ceil(left_s) : 0;
            if ((!has_shown || cnt != shown) && cnt > 0) {
                cue_state(cue, "countdown", 0);
                cue_show("starting in %d", cnt);
                shown = cnt;
                has_shown = 1;
            }
            if (left_s <= 0 && count >= need)
                break;
        } else if (has_since) {
            cue_state(cue, "waiting", 0);
            cue_show("moved (pitch %.1f deg, rate %.0f deg/s): hold it upright and still",
                     io.pitch, io.rate);
            has_since = has_shown = 0;
        }
        if (c->live_every_s && tt - t_live >= c->live_every_s) {
            t_live = tt;
            cue_show("live waiting for the start: pitch=%+.1f deg rate=%+.0f deg/s "
                     "battery=%.2f V", io.pitch, io.rate, vbat);
        }
        if (tt > t_end)
            stop_with(R_CALIBRATION, "the robot was not held upright (within %g deg) and "
                      "still (%g deg/s) for %g s within %g s: not starting", within, still,
                      countdown, c->start_wait_s);
        body = clock_now() - tt; /* the whole body, as the balancing loop's */
        costs[count % keep] = body;
        count++;
        deadline += period;
        woke = clock_sleep_until(deadline);
        late = woke - deadline;
        if (late > period)
            deadline = woke;
        tt = woke;
    }
    n = count < keep ? count : keep;
    sum = 0.0;
    for (k = count - n; k < count; k++) /* the last n, oldest first (as Python's sum) */
        sum += costs[k % keep];
    cost = sum / n;
    *period_out = (tt - t_first) / (count > 1 ? count : 1);
    free(costs);
    if (cost * c->period_margin > period) {
        int ms = holdable_ms(cost, c->period_margin);
        rebuild_hint(t, ms, hint, sizeof hint);
        stop_with(R_PERIOD, "the loop takes %.2f ms on this brick (mean of %ld loops: the "
                  "whole loop body, motors in run-direct at duty 0), so with a margin of %g "
                  "it holds a period of %d ms, not the table's %g ms: not starting; %s", cost * 1e3, n,
                  c->period_margin, ms, period * 1e3, hint);
    }
    *cost_out = cost;
}

static Log g_log;
static int g_have_log = 0;

/* the control loop; returns only by a Stop */
static void balance(const Table *tb, Devices *dev, const Config *c, Estimator *est)
{
    double period = tb->period, vmax = tb->vmax, fall = c->fall_limit_deg;
    double sat_limit = c->saturation_fall_s, refresh = c->battery_refresh_s;
    long every = (long)c->log_every, k = 0, window;
    double limit = c->overrun_limit_s, live = c->live_every_s, tolerance = 0.5 * period;
    double warn = c->period_warn, stop_off = c->period_stop, vbat, t, t0, t_bat, t_live;
    double t_win, deadline, late_since = 0.0, sat_since = 0.0, late = 0.0, busy, woke;
    double body = 0.0;
    int has_late = 0, has_sat = 0;
    LoopIO io;
    char fell[256], hint[512], msg[512];
    if (every < 1)
        every = 1;
    window = round_even(c->period_window_s / period);
    if (window < 10)
        window = 10;
    vbat = battery_volts(&dev->battery);
    est_restart_wheels(est); /* the wheels' zero: this first balancing tick */
    est->track = c->gyro_drift_tau_s > 0;
    motor_run_direct(&dev->m[0]); /* already in run-direct at duty 0: a no-op */
    motor_run_direct(&dev->m[1]);
    wd_arm(&dev->stopper, c->has_watchdog ? c->watchdog_s : 0.8 * limit);
    t = t0 = clock_sleep_until(clock_now()); /* loop 0 starts like every other loop */
    t_bat = t_live = t_win = t0;
    deadline = t0;
    for (;;) {
        wd_beat();
        loop_io(dev, tb, est, vbat, vmax, t, &io);
        fell[0] = 0;
        if (fabs(io.pitch) > fall) {
            snprintf(fell, sizeof fell, "pitch %.1f deg beyond the limit %g deg", io.pitch,
                     fall);
        } else if (labs(io.d) >= 100) {
            if (!has_sat) {
                sat_since = t;
                has_sat = 1;
            }
            if (t - sat_since > sat_limit)
                snprintf(fell, sizeof fell, "the duty was saturated at %ld %% for %.2f s "
                         "(limit %g s)", io.d, t - sat_since, sat_limit);
        } else {
            has_sat = 0;
        }
        if (fell[0]) { /* no new duty: the motors are stopped below */
            io.u = 0.0;
            io.d = 0;
        } else {
            motor_duty(&dev->m[0], io.d, 0);
            motor_duty(&dev->m[1], io.d, 0);
        }
        busy = clock_now() - t;
        if (k % every == 0 || fell[0]) {
            double row[15];
            row[0] = t - t0; row[1] = io.dt; row[2] = late; row[3] = busy;
            row[4] = io.pitch; row[5] = io.rate; row[6] = io.x[0] * RAD2DEG;
            row[7] = io.x[1] * RAD2DEG; row[8] = io.x[4]; row[9] = io.u;
            row[10] = (double)io.d; row[11] = vbat; row[12] = io.raw; row[13] = est->offset;
            row[14] = body;
            log_row(&g_log, row);
        }
        if (fell[0])
            stop_with(R_FELL, "fell over: %s at t = %.2f s", fell, t - t0);
        if (t - t_bat >= refresh) {
            vbat = 0.8 * vbat + 0.2 * battery_volts(&dev->battery); /* sags under load */
            t_bat = t;
        }
        k++;
        if (k % window == 0) {
            double mean = (t - t_win) / window, off = mean / period - 1.0;
            t_win = t;
            if (fabs(off) > warn) {
                snprintf(msg, sizeof msg, "the loop period averaged %.2f ms over the last %ld "
                         "loops, %+.0f %% off the table's %g ms", mean * 1e3, window,
                         off * 100, period * 1e3);
                log_note(&g_log, t - t0, mean, off, msg);
                if (fabs(off) > stop_off) {
                    rebuild_hint(tb, (int)ceil(mean * 1e3), hint, sizeof hint);
                    stop_with(R_OVERRUN, "%s (limit %.0f %%): the brick cannot keep up; %s",
                              msg, stop_off * 100, hint);
                }
                say("%s", msg);
            }
        }
        if (live && t - t_live >= live) {
            t_live = t;
            if (printf("live t=%.1f s period=%.2f ms pitch=%+.1f deg battery=%.2f V\n",
                       t - t0, (t - t0) / k * 1e3, io.pitch, vbat) < 0
                || fflush(stdout) != 0) {
                int e = errno;
                check_signal();
                stop_with(R_LOST, "cannot write to the host ([Errno %d] %s)", e, strerr(e));
            }
        }
        if (c->has_duration && t - t0 >= c->duration_s)
            stop_with(R_DURATION, "ran for the requested %g s", c->duration_s);
        body = clock_now() - t; /* wake-up to here: the whole body (logged in the next row) */
        deadline += period;
        woke = clock_sleep_until(deadline);
        late = woke - deadline;
        if (late > tolerance) { /* overran: start again from now, do not catch up */
            if (!has_late) {
                late_since = deadline;
                has_late = 1;
            }
            if (woke - late_since >= limit)
                stop_with(R_OVERRUN, "the loop ran late for %.3f s (period %g s, limit %g s):"
                          " the brick cannot keep up; use a table with a longer period",
                          woke - late_since, period, limit);
            deadline = woke;
        } else {
            has_late = 0;
        }
        t = woke;
    }
}

/* ------------------------------------------------------------------ main */

static char g_here[PATHN];

static void find_here(const char *argv0)
{
    char exe[PATHN];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    char *slash;
    if (n > 0) {
        exe[n] = 0;
    } else if (realpath(argv0, exe) == NULL) {
        strncpy(exe, argv0, sizeof exe - 1);
        exe[sizeof exe - 1] = 0;
    }
    slash = strrchr(exe, '/');
    if (slash == NULL)
        strcpy(g_here, ".");
    else if (slash == exe)
        strcpy(g_here, "/");
    else {
        *slash = 0;
        strcpy(g_here, exe);
    }
}

static void usage(FILE *out)
{
    fputs("usage: twrbalance [-h] [--table TABLE] [--config CONFIG] [--duration DURATION_S]\n"
          "                  [--initial-pitch INITIAL_PITCH_DEG] [--log-dir LOG_DIR]\n"
          "                  [--link-timeout S] [--detached] [--realtime] [--check]\n"
          "                  [--time-loop N]\n",
          out);
}

static void bad_arg(const char *fmt, const char *arg)
{
    usage(stderr);
    fputs("twrbalance: error: ", stderr);
    fprintf(stderr, fmt, arg);
    fputc('\n', stderr);
    exit(2);
}

static double float_arg(const char *opt, const char *v)
{
    char *end;
    double d;
    if (v == NULL)
        bad_arg("argument %s: expected one argument", opt);
    d = strtod(v, &end);
    if (end == v || *end)
        bad_arg("argument: invalid float value: '%s'", v);
    return d;
}

typedef struct {
    const char *table, *config, *log_dir;
    double duration, pitch, link_timeout;
    int has_duration, has_pitch, has_link_timeout, detached, check, realtime;
    long time_loops;
} Args;

static void parse_args(int argc, char **argv, Args *a)
{
    int k;
    static char table[PATHN], config[PATHN];
    join(table, g_here, "table.json");
    join(config, g_here, "config.json");
    memset(a, 0, sizeof *a);
    a->table = table;
    a->config = config;
    for (k = 1; k < argc; k++) {
        char opt[64];
        const char *v = NULL, *eq = strchr(argv[k], '=');
        if (eq && !strncmp(argv[k], "--", 2) && (size_t)(eq - argv[k]) < sizeof opt) {
            memcpy(opt, argv[k], (size_t)(eq - argv[k]));
            opt[eq - argv[k]] = 0;
            v = eq + 1;
        } else {
            strncpy(opt, argv[k], sizeof opt - 1);
            opt[sizeof opt - 1] = 0;
        }
#define VALUE() (v != NULL ? v : (k + 1 < argc ? argv[++k] : NULL))
        if (!strcmp(opt, "-h") || !strcmp(opt, "--help")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(opt, "--check")) {
            a->check = 1;
        } else if (!strcmp(opt, "--table")) {
            a->table = VALUE();
        } else if (!strcmp(opt, "--config")) {
            a->config = VALUE();
        } else if (!strcmp(opt, "--log-dir")) {
            a->log_dir = VALUE();
        } else if (!strcmp(opt, "--duration")) {
            a->duration = float_arg(opt, VALUE());
            a->has_duration = 1;
        } else if (!strcmp(opt, "--initial-pitch")) {
            a->pitch = float_arg(opt, VALUE());
            a->has_pitch = 1;
        } else if (!strcmp(opt, "--time-loop")) {
            a->time_loops = (long)float_arg(opt, VALUE());
            if (a->time_loops < 1)
                bad_arg("argument %s: expected a count >= 1", opt);
        } else if (!strcmp(opt, "--link-timeout")) {
            a->link_timeout = float_arg(opt, VALUE());
            a->has_link_timeout = 1;
        } else if (!strcmp(opt, "--detached")) {
            a->detached = 1;
        } else if (!strcmp(opt, "--realtime")) {
            a->realtime = 1;
        } else {
            bad_arg("unrecognized arguments: %s", argv[k]);
        }
        if (a->table == NULL || a->config == NULL || (!strcmp(opt, "--log-dir")
                                                      && a->log_dir == NULL))
            bad_arg("argument %s: expected one argument", opt);
#undef VALUE
    }
}

static JV *header_doc(const Table *t, const Config *c, const Devices *dev, double spread,
                      double v, double cost, double achieved, const Estimator *est,
                      const Args *a)
{
    JV *h = json_new(J_OBJ), *pv = json_num(PROGRAM_VERSION);
    JV *ctrl = json_get(t->doc, "controller"), *scen = json_get(t->doc, "scenario");
    pv->is_int = 1;
    pv->str = "3";
    json_set(h, "table_sha256", json_strv(t->sha256));
    json_set(h, "period_s", json_num(t->period));
    json_set(h, "vmax", json_num(t->vmax));
    json_set(h, "lookup", json_strv(t->bilinear ? "bilinear" : "nearest"));
    json_set(h, "controller", ctrl ? ctrl : json_new(J_NULL));
    json_set(h, "scenario", scen ? scen : json_new(J_NULL));
    json_set(h, "gyro_offset_deg_s", json_num(dev->offset));
    json_set(h, "gyro_spread_deg_s", json_num(spread));
    json_set(h, "battery_v", json_num(v));
    json_set(h, "config", c->doc);
    json_set(h, "loop_cost_s", json_num(cost));
    json_set(h, "start_period_s", json_num(achieved));
    json_set(h, "start_pitch_deg", json_num(est->x[2] * RAD2DEG));
    json_set(h, "start_rate_deg_s", json_num(est->x[3] * RAD2DEG));
    json_set(h, "link_timeout_s", a->has_link_timeout ? json_num(a->link_timeout)
                                                      : json_new(J_NULL));
    json_set(h, "wheel_rate", json_strv(c->wheel_rate));
    json_set(h, "runtime", json_strv(RUNTIME));
    json_set(h, "realtime", json_strv(g_realtime ? g_realtime : "off"));
    json_set(h, "program_version", pv);
    json_set(h, "folder", json_strv(g_here));
    return h;
}

static Devices g_dev;
static int g_have_dev = 0, g_have_pid = 0;
static char g_pid_path[PATHN];

static int run_controller(const Table *t, Config *c, const Args *a)
{
    jmp_buf jb;
    static Estimator est;
    static Cue cue;
    static double t_start, v, spread, cost, achieved;
    char log_dir[PATHN], probs[4 * MSG];
    Outcome outcome;
    set_handlers(on_signal);
    if (c->log_dir[0] == '/')
        strncpy(log_dir, c->log_dir, PATHN - 1);
    else
        join(log_dir, g_here, c->log_dir);
    t_start = mono();
    g_jmp = &jb;
    if (setjmp(jb) == 0) {
        const char *lockstep = getenv(LOCKSTEP_ENV);
        char buf[256];
        wd_start(a->has_link_timeout, a->link_timeout);
        pidfile_take(log_dir, g_pid_path);
        g_have_pid = 1;
        if (lockstep && lockstep[0])
            lock_open(lockstep);
        g_dev_setup = 1;
        devices_open(&g_dev, c);
        g_dev_setup = 0;
        g_have_dev = 1;
        g_dev.by_speed = !strcmp(c->wheel_rate, "speed");
        cue_init(&cue);
        cue_state(&cue, "calibrating", 0);
        say("table %.12s: %s, period %g s, vmax %g V, %s lookup", t->sha256,
            meta_str(t, "controller", buf), t->period, t->vmax,
            t->bilinear ? "bilinear" : "nearest");
        v = battery_volts(&g_dev.battery);
        if (v < c->min_battery_v)
            stop_with(R_DEVICE, "battery at %.2f V (minimum %g V): charge it", v,
                      c->min_battery_v);
        say("battery %.2f V; calibrating the gyro: hold the robot still at %g deg", v,
            c->initial_pitch_deg);
        calibrate(&g_dev.gyro, c, &g_dev.offset, &spread);
        say("gyro offset %.2f deg/s", g_dev.offset);
        est_init(&est, g_dev.offset, c->initial_pitch_deg, c->gyro_sign, g_dev.by_speed,
                 (int)c->wheel_rate_window, c->gyro_drift_tau_s);
        wait_for_start(t, &g_dev, c, &est, &cue, &cost, &achieved);
        log_open(&g_log, log_dir, header_doc(t, c, &g_dev, spread, v, cost, achieved, &est, a));
        g_have_log = 1;
        cue_state(&cue, "balancing", 0);
        cue_show("balancing (loop %.1f ms of the %g ms period; log %s)", cost * 1e3,
                 t->period * 1e3, g_log.path);
        say("loop cost %.2f ms; balancing (log %s)", cost * 1e3, g_log.path);
        balance(t, &g_dev, c, &est);
    }
    /* the stop: from here on a signal is ignored */
    g_stopping = 1;
    g_in_stop = 1;
    g_dev_setup = 0;
    outcome = g_out;
    if (g_fired && outcome.reason != R_LOST && outcome.reason != R_OVERRUN)
        outcome = g_fired_out;
    probs[0] = 0;
    if (g_have_dev)
        devices_stop(&g_dev, probs, sizeof probs);
    wd_close();
    if (g_have_dev)
        devices_close(&g_dev);
    if (g_have_log) {
        JV *s = json_new(J_OBJ), *list = json_new(J_ARR);
        char *p, *nl, copy[4 * MSG];
        strcpy(copy, probs);
        for (p = copy; *p; p = nl + 1) {
            nl = strchr(p, '\n');
            if (nl)
                *nl = 0;
            json_append(list, json_strv(p));
            if (!nl)
                break;
        }
        json_set(s, "reason", json_strv(REASON[outcome.reason]));
        json_set(s, "message", json_strv(outcome.msg));
        json_set(s, "motor_stop_problems", list);
        json_set(s, "elapsed_s", json_num(mono() - t_start));
        fputs("# stop ", g_log.fh);
        json_dump(g_log.fh, s);
        fputc('\n', g_log.fh);
        if (fclose(g_log.fh) != 0)
            snprintf(probs + strlen(probs), sizeof probs - strlen(probs), "%slog: %s",
                     probs[0] ? "\n" : "", strerr(errno));
    }
    if (g_lock >= 0)
        close(g_lock);
    if (g_have_pid)
        unlink(g_pid_path);
    if (probs[0]) {
        char *p, *nl;
        for (p = probs; *p; p = nl + 1) {
            nl = strchr(p, '\n');
            if (nl)
                *nl = 0;
            say("problem while stopping: %s", p);
            if (!nl)
                break;
        }
    }
    say("%s%s", outcome.msg, g_have_dev ? " (motors stopped)" : " (motors untouched)");
    {
        Cue end;
        int code = EXIT_CODE[outcome.reason];
        int waited;
        cue_init(&end);
        cue_state(&end, code == 0 ? "ended" : "fault", code);
        /* the last tone's process under way before this one ends (at most 0.3 s: the
           motors are stopped already); it sounds on after the program's end */
        for (waited = 0; g_last_tone > 0 && waited < 30; waited++) {
            if (waitpid(g_last_tone, NULL, WNOHANG) != 0)
                break;
            nap(0.01);
        }
    }
    /* ignored, not handled: nothing after this may change the exit code */
    set_handlers(SIG_IGN);
    return EXIT_CODE[outcome.reason];
}

/* --realtime (the C runtime only, when the user allows it): the loop under SCHED_FIFO
   (half the top priority: the kernel's own threads stay above it) with its memory locked
   (no page fault in the loop); what could not be had is said, and the run goes on at
   normal priority. Returns what was applied: "fifo+mlock", "fifo", "mlock" or "none". */
static const char *go_realtime(void)
{
    struct sched_param sp;
    int fifo, locked;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = sched_get_priority_max(SCHED_FIFO) / 2;
    fifo = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    if (!fifo)
        say("--realtime: cannot run under SCHED_FIFO (%s): normal priority", strerr(errno));
    locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    if (!locked)
        say("--realtime: cannot lock the memory (%s)", strerr(errno));
    return fifo ? (locked ? "fifo+mlock" : "fifo") : (locked ? "mlock" : "none");
}

/* --time-loop N (the probe's, for this runtime): the costs [s] of one read, one duty
   write (the motors in run-direct at duty 0), the arithmetic on a table of the thesis
   grid's size, and N loops of the whole body flat out (row formatted and dropped,
   battery refresh); one JSON line on stdout (probe.py's time_loop, the same steps). */
static volatile double g_sink;

static int time_loop_mode(const Config *c, long loops)
{
    jmp_buf jb;
    static Table t;
    static Estimator est;
    static double periods[100000];
    double t0, t_prev, t_bat, vbat = 8.0, read_s, write_s, compute_s = 0.0, k5[5], *x, dt;
    int i, j, k, n = 100;
    LoopIO io;
    Outcome outcome;
    if (loops > 100000)
        loops = 100000;
    /* the probe's synthetic table (probe.py's synthetic_table) */
    t.ng = 4; t.k5 = -0.5; t.period = 0.01; t.vmax = 8.3; t.bilinear = 0;
    t.x3.lo = -20; t.x3.hi = 20; t.x3.step = 1; t.x3.n = 41;
    t.x4.lo = -130; t.x4.hi = 130; t.x4.step = 5; t.x4.n = 53;
    t.flat = (double *)malloc(sizeof(double) * 41 * 53 * 4);
    for (i = 0; i < 41; i++)
        for (j = 0; j < 53; j++) {
            double *cell = t.flat + ((size_t)i * 53 + j) * 4;
            cell[0] = -1.4; cell[1] = -1.5; cell[2] = -60.0 + 0.1 * i; cell[3] = -7.2 + 0.01 * j;
        }
    t.doc = json_new(J_OBJ);
    set_handlers(on_signal);
    g_jmp = &jb;
    if (setjmp(jb) == 0) {
        g_dev_setup = 1;
        devices_open(&g_dev, c); /* the motors are reset and stopped here */
        g_dev_setup = 0;
        g_have_dev = 1;
        g_dev.by_speed = 1;
        est_init(&est, 0.0, 0.0, 1.0, 1, 5, 0.0);
        motor_run_direct(&g_dev.m[0]); /* the motors in run-direct at duty 0 (probe 2) */
        motor_run_direct(&g_dev.m[1]);
        t0 = mono();
        for (k = 0; k < n; k++) {
            switch (k % 5) { /* the loop's five reads, in turn */
            case 0: g_sink = gyro_rate(&g_dev.gyro); break;
            case 1: g_sink = motor_position_deg(&g_dev.m[0]); break;
            case 2: g_sink = motor_position_deg(&g_dev.m[1]); break;
            case 3: g_sink = motor_speed_deg_s(&g_dev.m[0]); break;
            default: g_sink = motor_speed_deg_s(&g_dev.m[1]); break;
            }
        }
        read_s = (mono() - t0) / n;
        t0 = mono();
        for (k = 0; k < n; k++)
            motor_duty(&g_dev.m[k % 2], 0, 1); /* running at duty 0: the output updated */
        write_s = (mono() - t0) / n;
        motor_duty(&g_dev.m[0], 0, 1);
        motor_duty(&g_dev.m[1], 0, 1);
        for (k = 0; k < n; k++) {
            double u;
            t0 = mono();
            x = est_update(&est, t0, 0.0, 0.0, 0.0, &dt);
            table_gains(&t, 0.1 * (k % 7), 2.0 * (k % 5), k5);
            u = clampd(voltage(k5, x), 8.3);
            g_sink = duty_of(u, 8.0);
            compute_s += mono() - t0;
        }
        compute_s /= n;
        t_prev = t_bat = mono();
        for (k = 0; k < loops; k++) {
            double now, row[15];
            loop_io(&g_dev, &t, &est, vbat, 8.3, t_prev, &io);
            motor_duty(&g_dev.m[0], 0, 1);
            motor_duty(&g_dev.m[1], 0, 1);
            row[0] = 0.0; row[1] = io.dt; row[2] = 0.0; row[3] = mono() - t_prev;
            row[4] = io.pitch; row[5] = io.rate; row[6] = io.x[0]; row[7] = io.x[1];
            row[8] = io.x[4]; row[9] = io.u; row[10] = 0.0; row[11] = vbat;
            row[12] = io.raw; row[13] = est.offset; row[14] = 0.0;
            null_row(row); /* the row, formatted and dropped, as the waiting loop's */
            if (t_prev - t_bat >= 0.5) { /* the battery refresh, as the loop's */
                vbat = 0.8 * vbat + 0.2 * battery_volts(&g_dev.battery);
                t_bat = t_prev;
            }
            now = mono();
            periods[k] = now - t_prev;
            t_prev = now;
        }
        printf("{\"compute_s\": ");
        json_dump_num(stdout, compute_s);
        printf(", \"periods\": [");
        for (k = 0; k < loops; k++) {
            if (k)
                printf(", ");
            json_dump_num(stdout, periods[k]);
        }
        printf("], \"read_s\": ");
        json_dump_num(stdout, read_s);
        printf(", \"realtime\": \"%s\", \"runtime\": \"c\", \"write_s\": ",
               g_realtime ? g_realtime : "off");
        json_dump_num(stdout, write_s);
        printf("}\n");
        fflush(stdout);
        g_out.reason = R_STOPPED;
        strcpy(g_out.msg, "timed");
    }
    g_stopping = 1;
    g_in_stop = 1;
    outcome = g_out;
    {
        char probs[MSG];
        probs[0] = 0;
        if (g_have_dev) {
            devices_stop(&g_dev, probs, sizeof probs);
            devices_close(&g_dev);
        }
    }
    if (outcome.reason != R_STOPPED)
        say("%s", outcome.msg);
    set_handlers(SIG_IGN);
    return EXIT_CODE[outcome.reason];
}

int main(int argc, char **argv)
{
    jmp_buf jb;
    Args a;
    static Config c;
    static Table t;
    JV *over;
    const char *root = getenv(ROOT_ENV);
    strncpy(g_root, root && root[0] ? root : "/sys/class", PATHN - 1);
    find_here(argv[0]);
    parse_args(argc, argv, &a);
    over = json_new(J_OBJ);
    if (a.has_duration)
        json_set(over, "duration_s", json_num(a.duration));
    if (a.has_pitch)
        json_set(over, "initial_pitch_deg", json_num(a.pitch));
    if (a.log_dir)
        json_set(over, "log_dir", json_strv(a.log_dir));
    g_jmp = &jb;
    if (setjmp(jb) != 0) {
        say("%s", g_out.msg);
        return EXIT_CODE[g_out.reason];
    }
    load_config(a.config, over, &c);
    if (a.realtime && !a.check)
        g_realtime = go_realtime();
    if (a.time_loops > 0) /* the probe's: no table (it times a synthetic one) */
        return time_loop_mode(&c, a.time_loops);
    table_load(a.table, &t);
    if (a.has_link_timeout && !(a.link_timeout > 0 && is_finite(a.link_timeout)))
        stop_with(R_CONFIG, "--link-timeout must be > 0 seconds");
    if (a.detached && a.has_link_timeout)
        stop_with(R_CONFIG, "--detached and --link-timeout exclude each other: a detached run "
                  "has no host to watch");
    if (a.check) {
        printf("{\"c_runtime_version\": %d, \"config\": ", C_RUNTIME_VERSION);
        json_dump(stdout, c.doc);
        printf(", \"ok\": true, \"program_version\": %d, \"runtime\": \"%s\", \"table\": ",
               PROGRAM_VERSION, RUNTIME);
        table_summary(stdout, &t);
        printf("}\n");
        return 0;
    }
    return run_controller(&t, &c, &a);
}
