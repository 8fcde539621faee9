/*
 * hedra_simavr: runs the HEDRA board firmware (the -DHEDRA_SIM_PLANT build) in libsimavr
 * as an ATmega2560 at 16 MHz and bridges its UART0 to a pseudo-terminal, so that a host
 * talks to it exactly as to a Mega on USB serial.
 *
 *   hedra_simavr [options] FIRMWARE.elf
 *     --link PATH          also make PATH a symlink to the pty (removed on exit)
 *     --realtime           pace simulated time to the wall clock (default)
 *     --no-realtime        run as fast as the host allows (about 4x real time)
 *     --boot-ms N          on a port open, hold the MCU in reset N wall ms before it runs,
 *                          as a bootloader does (default 100; pyserial flushes its input
 *                          right after opening, which would eat an instant HELLO)
 *     --no-reset-on-open   do not reset the MCU when a client opens the port
 *     --sf-fault M@T[:D]   assert motor M's SF line (MC33926 fault, active low) at T ms of
 *                          simulated time after each reset, for D ms (default: for good);
 *                          may be given up to 8 times
 *     --sf-follows-d2      model the MC33926's SF output fully: it is also low while the
 *                          motor's D2 input is low (outputs disabled); for the real-pin build,
 *                          which drives D2 (the sim build does not)
 *     --control PATH       read commands, one a line, from PATH ("-" = stdin; the runner
 *                          then exits when stdin closes, like the mock board):
 *                            sf M 0|1         SF of motor M: 1 asserts the fault, 0 releases
 *                            driver-fault M / driver-ok M   the same (mock board words)
 *                            jam M 0|1        block motor M's simulated shaft (1) or free it
 *                            stall M / unstall M            the same (mock board words)
 *                            overload M 0|1   external torque back-driving motor M's shaft
 *                            fb M MV          motor M's current-sense (FB, ADC0+M) voltage, mV
 *                                             (0.525 V/A; real-pin build)
 *                            quad M N [HZ]    N quadrature steps (sign = direction) on motor
 *                                             M's encoder pins at HZ edges/s (default 2000),
 *                                             for the real-pin build's PCINT decoder
 *                            reset | reboot   reset the MCU now (the port stays open)
 *                            stats            print a STATS line on stdout (below)
 *                            outputs          print an OUTPUTS line: per motor the DIR, D2
 *                                             and EN pin levels and the PWM compare value
 *                                             and TOP (real-pin build)
 *                            quit             exit
 *                          each answered "OK <line>" or "ERR <line>" on stdout (not stats
 *                          and outputs)
 *     --quiet              no log lines on stderr
 *
 * stdout: the first line is "PTY <path>"; then command answers and, per "stats" command:
 *   STATS sim_ms=<simulated ms since reset> loops=<rising edges of D13>
 *         loop_hz=<steps per simulated second, first to latest step> busy_avg_us=<mean step>
 *         busy_max_us=<longest step> rx=<bytes to the MCU> tx=<bytes from the MCU>
 *         static_ram=<.data + .bss> stack_peak=<deepest stack since reset> ram_free=<rest>
 * (the runner paints the SRAM at each reset; stack_peak is where the paint was overwritten)
 * D13 is high while the firmware's position loop runs, so these are measured, not assumed.
 * Everything libsimavr prints goes to stderr.
 *
 * The MCU is reset (and its counters restarted) each time a client opens the pty slave: the
 * master sees POLLHUP while no slave is open. While no client has the port open the
 * simulation is paused (what it would do is not observable: the next open resets it).
 * The runner exits when its parent dies.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_interrupts.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

#define MOTORS 4
#define F_CPU_HZ 16000000u
#define SERVICE_CYCLES 4000u   /* 250 us of simulated time between I/O services (about 3
                                  bytes at 115200 baud; the UART fifo holds 64) */
#define SLOW_EVERY 40          /* port open/close, parent, control: every 10 ms */
#define RING 8192
#define UCSR0B_ADDR 0xC1
#define RAM_START 0x200 /* ATmega2560: SRAM after the 512 I/O addresses */
#define PAINT 0xA5
#define RXEN0_BIT 4

/* Pins the runner drives (see ../hedra_board/pins.h). SF of motor m: D34..D37 = PC3..PC0.
 * Jam input of motor m (sim plant only): D49..D46 = PL0..PL3. Loop pin: D13 = PB7. */
static const char kSfPort = 'C';
static const int kSfBit[MOTORS] = {3, 2, 1, 0};
static const char kD2Port = 'A'; /* D2 of motor m: D23, D25, D27, D29 = PA1, PA3, PA5, PA7 */
static const int kD2Bit[MOTORS] = {1, 3, 5, 7};
static const char kJamPort = 'L';
static const int kJamBit[MOTORS] = {0, 1, 2, 3};
static const int kOverloadBit[MOTORS] = {4, 5, 6, 7}; /* D45..D42 = PL4..PL7, sim plant only */
/* Encoder of motor m (real-pin build): A = PK(2m), B = PK(2m+1) (A8..A15). */
static const char kEncPort = 'K';
#define PINK_ADDR 0x106
#define PCMSK2_ADDR 0x6D
/* libsimavr 1.6 models pin-change interrupts only on port B of the ATmega2560; the runner
 * supplies PCINT2 (port K) for the encoder lines it drives: vector 11, PCICR.PCIE2 (0x68
 * bit 2), PCIFR.PCIF2 (0x3B bit 2). */
static avr_int_vector_t g_pcint2 = {
    .vector = 11,
    .enable = {.reg = 0x68, .bit = 2, .mask = 1},
    .raised = {.reg = 0x3B, .bit = 2, .mask = 1},
};

struct ring {
    uint8_t buf[RING];
    size_t head, tail; /* head: write, tail: read */
};

static size_t ring_count(const struct ring *r) { return (r->head + RING - r->tail) % RING; }
static int ring_put(struct ring *r, uint8_t b)
{
    if (ring_count(r) == RING - 1)
        return 0;
    r->buf[r->head] = b;
    r->head = (r->head + 1) % RING;
    return 1;
}

struct fault_event {
    int motor;
    uint64_t at_ms, dur_ms; /* dur 0 = for good */
};

static avr_t *g_avr;
static int g_master = -1;
static FILE *g_out;            /* the real stdout */
static int g_quiet;
static char g_link[512];
static volatile sig_atomic_t g_stop;

static struct ring g_rx, g_tx; /* rx: host -> MCU, tx: MCU -> host */
static int g_xon = 1;
static int g_client_open;

static int g_sf[MOTORS];       /* 1 = fault asserted (line low) */
static int g_sf_follows_d2;    /* model the MC33926: SF also low while D2 is low */
static int g_d2[MOTORS];
static int g_jam[MOTORS];
struct quad_gen {
    long long left;           /* steps still to emit, sign = direction */
    avr_cycle_count_t period; /* cycles between edges */
};
static struct quad_gen g_quad[MOTORS];
static int g_overload[MOTORS];
static uint32_t g_fb_mv[MOTORS]; /* MC33926 FB voltage on ADC0..3 (real-pin build), mV */
static struct fault_event g_events[8];
static int g_event_count;

static uint64_t g_reset_cycle;
static uint64_t g_loops, g_busy_count, g_busy_sum, g_busy_max, g_rise_cycle;
static uint64_t g_first_rise;
static uint32_t g_static_end; /* first SRAM address above .data + .bss */
static uint64_t g_rx_bytes, g_tx_bytes;

static void logf_(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void logf_(const char *fmt, ...)
{
    if (g_quiet)
        return;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "hedra_simavr: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static void sleep_ns(uint64_t ns)
{
    struct timespec ts = {(time_t)(ns / 1000000000ull), (long)(ns % 1000000000ull)};
    nanosleep(&ts, NULL);
}

static uint64_t sim_ms_since_reset(void)
{
    return (g_avr->cycle - g_reset_cycle) * 1000ull / F_CPU_HZ;
}

/* --- simavr callbacks ------------------------------------------------------------- */

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    g_tx_bytes++;
    if (g_client_open)
        ring_put(&g_tx, (uint8_t)value);
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    g_xon = 1;
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value)
        g_xon = 0;
}

static void on_loop_pin(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) {
        g_rise_cycle = g_avr->cycle;
        if (!g_loops)
            g_first_rise = g_rise_cycle;
        g_loops++;
    } else if (g_rise_cycle) {
        uint64_t busy = g_avr->cycle - g_rise_cycle;
        g_busy_count++;
        g_busy_sum += busy;
        if (busy > g_busy_max)
            g_busy_max = busy;
    }
}

static void drive_inputs(void);

static void on_d2_pin(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    int m = (int)(intptr_t)param;
    if (g_d2[m] != (value != 0)) {
        g_d2[m] = value != 0;
        if (g_sf_follows_d2)
            drive_inputs();
    }
}

/* --- input pins --------------------------------------------------------------------- */

/* Drives one input pin: the level is kept as the port's "external" state (so that firmware
 * writes to PORTx do not override it) and raised on the pin's IRQ. */
static void drive_port_n(char port, const int *bits, const int *asserted, int n, int active_low)
{
    avr_ioport_external_t ext = {.name = port, .mask = 0, .value = 0};
    for (int i = 0; i < n; i++) {
        int level = asserted[i] ? !active_low : active_low;
        ext.mask |= 1u << bits[i];
        if (level)
            ext.value |= 1u << bits[i];
    }
    avr_ioctl(g_avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(port), &ext);
    for (int i = 0; i < n; i++) {
        avr_irq_t *irq = avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ(port), bits[i]);
        int level = asserted[i] ? !active_low : active_low;
        /* The IRQ is filtered (only changes propagate) and a reset clears the PIN register
         * behind its back: raise the opposite level first so the PIN bit is rewritten. */
        avr_raise_irq(irq, !level);
        avr_raise_irq(irq, level);
    }
}

static void drive_port(char port, const int *bits, const int *asserted, int active_low)
{
    drive_port_n(port, bits, asserted, MOTORS, active_low);
}

static void drive_inputs(void)
{
    int sf[MOTORS];
    for (int m = 0; m < MOTORS; m++)
        sf[m] = g_sf[m] || (g_sf_follows_d2 && !g_d2[m]);
    drive_port(kSfPort, kSfBit, sf, 1);     /* SF: active low */
    /* port L carries both plant inputs (active low): jam on PL0..3, overload on PL4..7 */
    int bits[2 * MOTORS], on[2 * MOTORS];
    for (int m = 0; m < MOTORS; m++) {
        bits[m] = kJamBit[m];
        on[m] = g_jam[m];
        bits[MOTORS + m] = kOverloadBit[m];
        on[MOTORS + m] = g_overload[m];
    }
    drive_port_n(kJamPort, bits, on, 2 * MOTORS, 1);
    for (int m = 0; m < MOTORS; m++)
        avr_raise_irq(avr_io_getirq(g_avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + m), g_fb_mv[m]);
}

/* Fills the SRAM with a pattern: what the firmware never writes (above .bss, below the
 * deepest stack frame) keeps it, so the stack's high-water mark can be read later. */
static void paint_ram(void)
{
    for (uint32_t a = RAM_START; a <= g_avr->ramend; a++)
        g_avr->data[a] = PAINT;
}

static unsigned stack_peak(void)
{
    uint32_t a = g_static_end;
    while (a <= g_avr->ramend && g_avr->data[a] == PAINT)
        a++;
    return (unsigned)(g_avr->ramend + 1 - a);
}

static void mcu_reset(const char *why)
{
    avr_reset(g_avr);
    paint_ram();
    g_reset_cycle = g_avr->cycle;
    g_xon = 1;
    for (int m = 0; m < MOTORS; m++) {
        g_d2[m] = 0; /* inputs after reset: the carrier pulls D2 low */
        g_quad[m].left = 0;
    }
    g_loops = g_busy_count = g_busy_sum = g_busy_max = g_rise_cycle = 0;
    g_rx_bytes = g_tx_bytes = 0;
    drive_inputs();
    logf_("MCU reset (%s)", why);
}

/* --- quadrature encoder signals (for the real-pin build's PCINT decoder) ------------ */

/* AB (A = bit 1) for increasing counts: 00 10 11 01 (A leads B), as the firmware decodes. */
static const uint8_t kGray[4] = {0, 2, 3, 1};

static avr_cycle_count_t quad_edge(avr_t *avr, avr_cycle_count_t when, void *param)
{
    int m = (int)(intptr_t)param;
    struct quad_gen *q = &g_quad[m];
    if (q->left == 0)
        return 0;
    uint8_t pins = avr->data[PINK_ADDR];
    uint8_t ab = (uint8_t)((((pins >> (2 * m)) & 1) << 1) | ((pins >> (2 * m + 1)) & 1));
    int i = 0;
    while (i < 4 && kGray[i] != ab)
        i++;
    uint8_t next = kGray[(i + (q->left > 0 ? 1 : 3)) & 3];
    q->left += q->left > 0 ? -1 : 1;
    /* exactly one of A and B changes: raise only that pin (each raise is a pin change) */
    int bit = (next ^ ab) & 2 ? 2 * m : 2 * m + 1;
    int level = (next ^ ab) & 2 ? (next >> 1) & 1 : next & 1;
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(kEncPort), bit), level);
    if (avr->data[PCMSK2_ADDR] & (1u << bit))
        avr_raise_interrupt(avr, &g_pcint2);
    return q->left ? when + q->period : 0;
}

static int quad_start(int m, long long steps, long rate_hz)
{
    if (rate_hz <= 0 || rate_hz > 1000000)
        return 0;
    avr_cycle_timer_cancel(g_avr, quad_edge, (void *)(intptr_t)m);
    g_quad[m].left = steps;
    g_quad[m].period = F_CPU_HZ / (avr_cycle_count_t)rate_hz;
    if (steps)
        avr_cycle_timer_register(g_avr, g_quad[m].period, quad_edge, (void *)(intptr_t)m);
    return 1;
}

/* --- commands ----------------------------------------------------------------------- */

static void print_stats(void)
{
    uint64_t ms = sim_ms_since_reset();
    /* Rate between the first and the latest step (the boot before the first is not counted). */
    double span = (double)(g_rise_cycle - g_first_rise) / F_CPU_HZ;
    double hz = g_loops > 1 && span > 0 ? (double)(g_loops - 1) / span : 0.0;
    double avg_us =
        g_busy_count ? (double)g_busy_sum / (double)g_busy_count * 1e6 / F_CPU_HZ : 0.0;
    fprintf(g_out,
            "STATS sim_ms=%llu loops=%llu loop_hz=%.1f busy_avg_us=%.1f busy_max_us=%.1f "
            "rx=%llu tx=%llu static_ram=%u stack_peak=%u ram_free=%u\n",
            (unsigned long long)ms, (unsigned long long)g_loops, hz, avg_us,
            (double)g_busy_max * 1e6 / F_CPU_HZ, (unsigned long long)g_rx_bytes,
            (unsigned long long)g_tx_bytes, (unsigned)(g_static_end - RAM_START), stack_peak(),
            (unsigned)(g_avr->ramend + 1 - g_static_end) - stack_peak());
    fflush(g_out);
}

/* The real-pin build's bridge outputs as the MCU drives them (pins.h): per motor the IN2 (DIR)
 * and D2 bits of PORTA, EN of PORTC, and the PWM compare value and TOP of its timer (simavr
 * does not generate the phase-correct PWM waveform, so the registers are reported). */
static uint16_t reg16(uint16_t lo) { return (uint16_t)(g_avr->data[lo] | (g_avr->data[lo + 1] << 8)); }

static void print_outputs(void)
{
    static const uint16_t ocr[MOTORS] = {0xA8, 0xAA, 0xAC, 0x98}; /* OCR4A/B/C, OCR3A */
    static const uint16_t icr[MOTORS] = {0xA6, 0xA6, 0xA6, 0x96}; /* ICR4, ICR3 */
    uint8_t porta = g_avr->data[0x22], portc = g_avr->data[0x28];
    fprintf(g_out, "OUTPUTS");
    for (int m = 0; m < MOTORS; m++)
        fprintf(g_out, " m%d=dir:%d,d2:%d,en:%d,pwm:%u,top:%u", m, (porta >> (2 * m)) & 1,
                (porta >> (2 * m + 1)) & 1, (portc >> (7 - m)) & 1, reg16(ocr[m]), reg16(icr[m]));
    fprintf(g_out, "\n");
    fflush(g_out);
}

static void answer(int ok, const char *line)
{
    fprintf(g_out, "%s %s\n", ok ? "OK" : "ERR", line);
    fflush(g_out);
}

/* One control line; the words of the mock board (hedra_driver.mock_board) are accepted
 * too, and every command but "stats" is answered "OK <line>" or "ERR <line>". */
static void command(char *line)
{
    int m = -1, v = -1;
    char word[32];
    while (*line == ' ' || *line == '\t')
        line++;
    size_t n = strlen(line);
    while (n && (line[n - 1] == '\r' || line[n - 1] == ' '))
        line[--n] = 0;
    if (sscanf(line, "%31s", word) != 1)
        return;
    int args = sscanf(line, "%*s %d %d", &m, &v);
    int motor_ok = args >= 1 && m >= 0 && m < MOTORS;
    if (!strcmp(word, "sf") && args == 2 && motor_ok) {
        g_sf[m] = v != 0;
    } else if (!strcmp(word, "driver-fault") && motor_ok) {
        g_sf[m] = 1;
    } else if (!strcmp(word, "driver-ok") && motor_ok) {
        g_sf[m] = 0;
    } else if (!strcmp(word, "jam") && args == 2 && motor_ok) {
        g_jam[m] = v != 0;
    } else if (!strcmp(word, "stall") && motor_ok) {
        g_jam[m] = 1;
    } else if (!strcmp(word, "unstall") && motor_ok) {
        g_jam[m] = 0;
    } else if (!strcmp(word, "quad") && args == 2 && motor_ok) {
        long long steps = 0;
        long rate = 2000;
        sscanf(line, "%*s %*d %lld %ld", &steps, &rate);
        if (!quad_start(m, steps, rate)) {
            answer(0, line);
            return;
        }
    } else if (!strcmp(word, "fb") && args == 2 && motor_ok && v >= 0 && v <= 5000) {
        g_fb_mv[m] = (uint32_t)v;
    } else if (!strcmp(word, "overload") && args == 2 && motor_ok) {
        g_overload[m] = v != 0;
    } else if (!strcmp(word, "reset") || !strcmp(word, "reboot")) {
        mcu_reset("command");
        answer(1, line);
        return;
    } else if (!strcmp(word, "stats")) {
        print_stats();
        return;
    } else if (!strcmp(word, "outputs")) {
        print_outputs();
        return;
    } else if (!strcmp(word, "quit")) {
        g_stop = 1;
        answer(1, line);
        return;
    } else {
        logf_("unknown command: %s", line);
        answer(0, line);
        return;
    }
    drive_inputs();
    logf_("%s", line);
    answer(1, line);
}

static int g_control = -1;
static int g_control_is_stdin;
static char g_cmd[256];
static size_t g_cmd_len;

static void read_control(void)
{
    if (g_control < 0)
        return;
    char buf[256];
    ssize_t n = read(g_control, buf, sizeof buf);
    if (n == 0) { /* EOF: with stdin as the control channel, exit (as the mock board) */
        close(g_control);
        g_control = -1;
        if (g_control_is_stdin)
            g_stop = 1;
        return;
    }
    for (ssize_t i = 0; i < n; i++) {
        if (buf[i] == '\n' || g_cmd_len == sizeof g_cmd - 1) {
            g_cmd[g_cmd_len] = 0;
            command(g_cmd);
            g_cmd_len = 0;
        } else {
            g_cmd[g_cmd_len++] = buf[i];
        }
    }
}

static void scheduled_faults(void)
{
    uint64_t ms = sim_ms_since_reset();
    int changed = 0;
    for (int i = 0; i < g_event_count; i++) {
        const struct fault_event *e = &g_events[i];
        int want = ms >= e->at_ms && (e->dur_ms == 0 || ms < e->at_ms + e->dur_ms);
        if (want != g_sf[e->motor]) {
            g_sf[e->motor] = want;
            changed = 1;
        }
    }
    if (changed)
        drive_inputs();
}

/* --- pty ---------------------------------------------------------------------------- */

static int open_pty(char *path, size_t size)
{
    int fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (fd < 0 || grantpt(fd) < 0 || unlockpt(fd) < 0)
        return -1;
    const char *name = ptsname(fd);
    if (!name)
        return -1;
    snprintf(path, size, "%s", name);
    /* Raw mode now, so that nothing is echoed or translated before the client sets its own
     * attributes. */
    int slave = open(path, O_RDWR | O_NOCTTY);
    if (slave >= 0) {
        struct termios t;
        if (tcgetattr(slave, &t) == 0) {
            cfmakeraw(&t);
            cfsetispeed(&t, B115200);
            cfsetospeed(&t, B115200);
            tcsetattr(slave, TCSANOW, &t);
        }
        close(slave);
    }
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    return fd;
}

/* 1 while some process has the slave open. */
static int slave_is_open(void)
{
    struct pollfd p = {.fd = g_master, .events = POLLIN};
    if (poll(&p, 1, 0) < 0)
        return g_client_open;
    return !(p.revents & POLLHUP);
}

static void pump_pty(void)
{
    /* host -> MCU */
    uint8_t buf[512];
    size_t room = RING - 1 - ring_count(&g_rx);
    if (room > sizeof buf)
        room = sizeof buf;
    if (room > 0) {
        ssize_t n = read(g_master, buf, room);
        for (ssize_t i = 0; i < n; i++)
            ring_put(&g_rx, buf[i]);
    }
    /* Feed the UART while its receiver is on and its fifo has room; simavr delivers the
     * bytes at the baud rate. */
    avr_irq_t *in = avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    while (g_xon && ring_count(&g_rx) && (g_avr->data[UCSR0B_ADDR] & (1 << RXEN0_BIT))) {
        uint8_t b = g_rx.buf[g_rx.tail];
        g_rx.tail = (g_rx.tail + 1) % RING;
        g_rx_bytes++;
        avr_raise_irq(in, b);
    }
    /* MCU -> host */
    while (ring_count(&g_tx)) {
        size_t n = g_tx.head >= g_tx.tail ? g_tx.head - g_tx.tail : RING - g_tx.tail;
        ssize_t w = write(g_master, g_tx.buf + g_tx.tail, n);
        if (w <= 0)
            break;
        g_tx.tail = (g_tx.tail + (size_t)w) % RING;
    }
}

/* --- main --------------------------------------------------------------------------- */

/* The firmware idles in SLEEP between interrupts; libsimavr then skips to the next timer
 * event and calls this. Its default usleep()s; the runner paces time itself. */
static void sleep_nothing(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long;
}

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: hedra_simavr [--link PATH] [--realtime|--no-realtime] [--boot-ms N]\n"
            "                    [--no-reset-on-open] [--sf-fault M@T[:D]]... [--sf-follows-d2]\n"
            "                    [--control PATH]\n"
            "                    [--quiet] FIRMWARE.elf\n");
}

int main(int argc, char **argv)
{
    const char *elf = NULL, *control = NULL;
    int realtime = 1, reset_on_open = 1;
    long boot_ms = 100;

    /* Our own stdout carries the PTY and STATS lines; libsimavr's printf goes to stderr. */
    int out_fd = dup(1);
    g_out = fdopen(out_fd, "w");
    dup2(2, 1);

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--link") && i + 1 < argc) {
            snprintf(g_link, sizeof g_link, "%s", argv[++i]);
        } else if (!strcmp(a, "--realtime")) {
            realtime = 1;
        } else if (!strcmp(a, "--no-realtime")) {
            realtime = 0;
        } else if (!strcmp(a, "--boot-ms") && i + 1 < argc) {
            boot_ms = strtol(argv[++i], NULL, 10);
        } else if (!strcmp(a, "--no-reset-on-open")) {
            reset_on_open = 0;
        } else if (!strcmp(a, "--sf-fault") && i + 1 < argc && g_event_count < 8) {
            struct fault_event e = {0, 0, 0};
            unsigned long long at = 0, dur = 0;
            int n = sscanf(argv[++i], "%d@%llu:%llu", &e.motor, &at, &dur);
            if (n < 2 || e.motor < 0 || e.motor >= MOTORS) {
                usage();
                return 2;
            }
            e.at_ms = at;
            e.dur_ms = n == 3 ? dur : 0;
            g_events[g_event_count++] = e;
        } else if (!strcmp(a, "--control") && i + 1 < argc) {
            control = argv[++i];
        } else if (!strcmp(a, "--sf-follows-d2")) {
            g_sf_follows_d2 = 1;
        } else if (!strcmp(a, "--quiet")) {
            g_quiet = 1;
        } else if (a[0] == '-' && a[1]) {
            usage();
            return 2;
        } else {
            elf = a;
        }
    }
    if (!elf) {
        usage();
        return 2;
    }

    pid_t parent = getppid();
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() != parent)
        return 0;
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGHUP, on_signal);
    signal(SIGPIPE, SIG_IGN);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "hedra_simavr: cannot read %s\n", elf);
        return 1;
    }
    g_avr = avr_make_mcu_by_name("atmega2560");
    if (!g_avr) {
        fprintf(stderr, "hedra_simavr: libsimavr has no atmega2560\n");
        return 1;
    }
    avr_init(g_avr);
    avr_register_vector(g_avr, &g_pcint2);
    fw.frequency = F_CPU_HZ;
    avr_load_firmware(g_avr, &fw);
    g_static_end = RAM_START + fw.datasize + fw.bsssize;
    g_avr->frequency = F_CPU_HZ;
    g_avr->sleep = sleep_nothing;
    g_avr->vcc = g_avr->avcc = g_avr->aref = 5000; /* mV: the Mega's 5 V, ADC on AVcc */

    uint32_t flags = 0;
    avr_ioctl(g_avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(g_avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, NULL);
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 7), on_loop_pin,
                            NULL);
    for (int m = 0; m < MOTORS; m++)
        avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ(kD2Port), kD2Bit[m]),
                                on_d2_pin, (void *)(intptr_t)m);

    char path[256];
    g_master = open_pty(path, sizeof path);
    if (g_master < 0) {
        perror("hedra_simavr: pty");
        return 1;
    }
    if (g_link[0]) {
        unlink(g_link);
        if (symlink(path, g_link) != 0) {
            perror("hedra_simavr: --link");
            g_link[0] = 0;
        }
    }
    if (control) {
        g_control_is_stdin = !strcmp(control, "-");
        g_control = g_control_is_stdin ? dup(0) : open(control, O_RDONLY | O_NONBLOCK);
        if (g_control < 0) {
            perror("hedra_simavr: --control");
            return 1;
        }
        fcntl(g_control, F_SETFL, fcntl(g_control, F_GETFL) | O_NONBLOCK);
    }

    mcu_reset("start");
    fprintf(g_out, "PTY %s\n", path);
    fflush(g_out);
    logf_("%s on %s (%s)", elf, path, realtime ? "real time" : "free running");

    uint64_t wall0 = now_ns(), cycle0 = g_avr->cycle;
    unsigned slow = 0;
    while (!g_stop) {
        /* Every 10 ms of simulated time (and while paused): the port, the parent, commands. */
        if (++slow >= SLOW_EVERY || !g_client_open) {
            slow = 0;
            if (getppid() != parent)
                break;
            int open_now = slave_is_open();
            if (open_now && !g_client_open) {
                g_client_open = 1;
                if (reset_on_open) {
                    /* What the client writes meanwhile waits in g_rx and reaches the UART
                     * once the firmware has enabled its receiver. */
                    sleep_ns((uint64_t)boot_ms * 1000000ull);
                    mcu_reset("port opened");
                }
                wall0 = now_ns();
                cycle0 = g_avr->cycle;
            } else if (!open_now && g_client_open) {
                g_client_open = 0;
                g_tx.head = g_tx.tail = 0;
                g_rx.head = g_rx.tail = 0;
                logf_("port closed");
            }
            read_control();
            if (!g_client_open && reset_on_open) {
                sleep_ns(2000000); /* paused until the next open resets the MCU */
                continue;
            }
        }

        uint64_t until = g_avr->cycle + SERVICE_CYCLES;
        while (g_avr->cycle < until) {
            int state = avr_run(g_avr);
            if (state == cpu_Done || state == cpu_Crashed) {
                fprintf(stderr, "hedra_simavr: MCU %s at cycle %llu\n",
                        state == cpu_Done ? "stopped" : "crashed",
                        (unsigned long long)g_avr->cycle);
                g_stop = 1;
                break;
            }
        }
        scheduled_faults();
        if (g_client_open)
            pump_pty();
        if (realtime) {
            uint64_t sim_ns = (g_avr->cycle - cycle0) * 1000ull / (F_CPU_HZ / 1000000u);
            uint64_t wall = now_ns() - wall0;
            if (sim_ns > wall + 1000000ull)
                sleep_ns(sim_ns - wall);
            else if (wall > sim_ns + 200000000ull) {
                /* The host cannot keep up: re-anchor rather than run in bursts. */
                wall0 = now_ns();
                cycle0 = g_avr->cycle;
            }
        }
    }
    if (g_link[0])
        unlink(g_link);
    return 0;
}
