/* pneu_sim: run the valve-array firmware in simavr, with its UART on a pty and a pin log.
 *
 *   pneu_sim FIRMWARE.elf [--link PATH] [--pin-log FILE] [--speed X] [--duration S] [--baud B]
 *            [--clock-file FILE] [--rx-log FILE] [--sensor-mv MV] [--boot-on-first-byte]
 *
 * Prints the pty path (the --link symlink when given, else the pty's own name) as the first
 * line of stdout, then runs until SIGINT/SIGTERM or --duration seconds of simulated time.
 * The pin log is CSV "t_ms,pin,value": the simulated time in ms, the valve pin's name from
 * pinmap.h (c0_inflate, c0_exhaust, ...) and 0/1. One line per valve pin at t=0 gives the
 * initial state; then one line per change.
 *
 * Why not simavr's uart_pty part: it always creates the fixed link /tmp/simavr-uart0, so
 * two simulators on one machine would fight over it. This harness owns its pty instead.
 * --speed 1 (the default) keeps simulated time from running ahead of the wall clock, so a
 * host sees the firmware at its real speed (heartbeat timeouts included); --speed 0 runs
 * as fast as the host CPU allows. It can only run slower than real time, never faster.
 * --boot-on-first-byte holds the board in reset until the host writes its first byte, as a real
 * Uno that the port's DTR line resets: that first frame then arrives straight after boot,
 * while setup() runs and the UART is not listening yet (tests/firmware/test_link_loss.py).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <stdarg.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"
#include "sim_irq.h"
#include "sim_cycle_timers.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "avr_adc.h"

#include "pinmap.h"

#define N_VALVE_PINS (2 * PNEU_N_CHAMBERS)
#define SLICE_US 250
#define INQ_SIZE 65536

static volatile sig_atomic_t stop_requested;
static avr_t *avr;
static FILE *pin_log;
static int master_fd = -1;

static char pin_names[N_VALVE_PINS][24];
static int pin_values[N_VALVE_PINS];
static int pin_log_dirty;

static uint8_t inq[INQ_SIZE];
static size_t inq_head, inq_len;
static int uart_xon = 1;
static uint8_t outbuf[4096];
static size_t out_len;

static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static double sim_ms(void) { return (double)avr->cycle * 1000.0 / (double)avr->frequency; }

static void pin_changed(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    int k = (int)(intptr_t)param;
    int v = value ? 1 : 0;
    if (v == pin_values[k]) return;
    pin_values[k] = v;
    if (pin_log) {
        fprintf(pin_log, "%.4f,%s,%d\n", sim_ms(), pin_names[k], v);
        pin_log_dirty = 1;
    }
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (out_len < sizeof outbuf) outbuf[out_len++] = (uint8_t)value;
}
static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)value; (void)param; uart_xon = 1;
}
static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)value; (void)param; uart_xon = 0;
}

/* Arduino Uno pin number to AVR port and bit. */
static int uno_port_bit(int pin, char *port, int *bit) {
    if (pin >= 0 && pin <= 7) { *port = 'D'; *bit = pin; return 0; }
    if (pin >= 8 && pin <= 13) { *port = 'B'; *bit = pin - 8; return 0; }
    if (pin >= 14 && pin <= 19) { *port = 'C'; *bit = pin - 14; return 0; }
    return -1;
}

static int open_pty(const char *link, char *name, size_t name_len) {
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) || unlockpt(m)) { perror("pneu_sim: pty"); return -1; }
    const char *slave = ptsname(m);
    if (!slave) { perror("pneu_sim: ptsname"); return -1; }
    /* Raw mode on the slave side: no echo, no CR/LF translation, 8-bit clean. */
    int s = open(slave, O_RDWR | O_NOCTTY);
    if (s < 0) { perror("pneu_sim: open slave"); return -1; }
    struct termios tio;
    tcgetattr(s, &tio);
    cfmakeraw(&tio);
    tcsetattr(s, TCSANOW, &tio);
    /* Keeping a slave descriptor open means the master never sees EIO when the host closes
     * and reopens the port. Output with no reader is dropped below, as on a real UART. */
    fcntl(m, F_SETFL, fcntl(m, F_GETFL) | O_NONBLOCK);
    snprintf(name, name_len, "%s", slave);
    if (link) {
        unlink(link);
        if (symlink(slave, link) != 0) { perror("pneu_sim: symlink"); return -1; }
        snprintf(name, name_len, "%s", link);
    }
    return m;
}

static void pump_io(avr_irq_t *uart_in) {
    if (inq_len < INQ_SIZE) {
        size_t tail = (inq_head + inq_len) % INQ_SIZE;
        size_t room = tail >= inq_head ? INQ_SIZE - tail : inq_head - tail;
        if (room > INQ_SIZE - inq_len) room = INQ_SIZE - inq_len;
        ssize_t n = read(master_fd, inq + tail, room);
        if (n > 0) inq_len += (size_t)n;
    }
    (void)uart_in;
    if (out_len) {
        ssize_t n = write(master_fd, outbuf, out_len);
        /* EAGAIN: nobody reads the port and its buffer is full; the bytes are lost. */
        (void)n;
        out_len = 0;
    }
}

/* Host bytes enter the UART at the line rate (10 bits per byte), as on a real wire: the
 * UART's receive FIFO then never overflows, and the firmware sees realistic timing. */
static avr_irq_t *uart_in_irq;
static FILE *rx_log;  /* --rx-log: simulated ms at which each frame delimiter entered the UART */
static avr_cycle_count_t byte_cycles;
static avr_cycle_count_t feed_byte(struct avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a; (void)param;
    if (uart_xon && inq_len) {
        uint8_t b = inq[inq_head];
        inq_head = (inq_head + 1) % INQ_SIZE;
        --inq_len;
        avr_raise_irq(uart_in_irq, b);
        if (rx_log && b == 0) {
            fprintf(rx_log, "%.4f\n", sim_ms());
            fflush(rx_log);
        }
    }
    return when + byte_cycles;
}

static double wall_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* simavr logs to stdout by default, which would break the "pty path on the first line"
 * contract: send its messages to stderr instead, warnings and worse only. */
static void log_to_stderr(avr_t *a, const int level, const char *format, va_list ap) {
    (void)a;
    if (level <= LOG_WARNING && level != LOG_OUTPUT) vfprintf(stderr, format, ap);
}

static void usage(void) {
    fprintf(stderr, "usage: pneu_sim FIRMWARE.elf [--link PATH] [--pin-log FILE] [--speed X] [--duration S] [--baud B] [--clock-file F] [--rx-log F] [--sensor-mv MV] [--boot-on-first-byte]\n");
}

int main(int argc, char **argv) {
    const char *elf = NULL, *link = NULL, *log_path = NULL, *clock_path = NULL;
    double speed = 1.0, duration = 0.0, baud = (double)PNEU_BAUD, sensor_mv = 500.0;
    int boot_on_first_byte = 0;
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--link") && i + 1 < argc) link = argv[++i];
        else if (!strcmp(argv[i], "--pin-log") && i + 1 < argc) log_path = argv[++i];
        else if (!strcmp(argv[i], "--speed") && i + 1 < argc) speed = atof(argv[++i]);
        else if (!strcmp(argv[i], "--duration") && i + 1 < argc) duration = atof(argv[++i]);
        else if (!strcmp(argv[i], "--baud") && i + 1 < argc) baud = atof(argv[++i]);
        else if (!strcmp(argv[i], "--clock-file") && i + 1 < argc) clock_path = argv[++i];
        else if (!strcmp(argv[i], "--sensor-mv") && i + 1 < argc) sensor_mv = atof(argv[++i]);
        else if (!strcmp(argv[i], "--boot-on-first-byte")) boot_on_first_byte = 1;
        else if (!strcmp(argv[i], "--rx-log") && i + 1 < argc) {
            rx_log = fopen(argv[++i], "w");
            if (!rx_log) { perror("pneu_sim: rx log"); return 2; }
        }
        else if (argv[i][0] != '-' && !elf) elf = argv[i];
        else { usage(); return 2; }
    }
    if (!elf || speed < 0 || baud < 300) { usage(); return 2; }

    avr_global_logger_set(log_to_stderr);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) { fprintf(stderr, "pneu_sim: cannot read %s\n", elf); return 2; }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) { fprintf(stderr, "pneu_sim: no atmega328p core in libsimavr\n"); return 2; }
    avr_init(avr);
    avr->frequency = 16000000;
    avr_load_firmware(avr, &fw);
    avr->log = 1;  /* errors only */
    /* A 5 V board; every pressure sensor reads --sensor-mv (default 500 mV: 0 Pa gauge on the
     * 0.5..4.5 V sensor of config/hardware.yaml). */
    avr->vcc = avr->avcc = avr->aref = 5000;
    {
        const int channels[PNEU_N_CHAMBERS] = PNEU_SENSOR_CHANNELS;
        for (int i = 0; i < PNEU_N_CHAMBERS; ++i)
            if (channels[i] >= 0)
                avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channels[i]),
                              (uint32_t)sensor_mv);
    }

    if (log_path) {
        pin_log = fopen(log_path, "w");
        if (!pin_log) { perror("pneu_sim: pin log"); return 2; }
        fprintf(pin_log, "t_ms,pin,value\n");
    }
    const int inflate[PNEU_N_CHAMBERS] = PNEU_INFLATE_PINS;
    const int exhaust[PNEU_N_CHAMBERS] = PNEU_EXHAUST_PINS;
    for (int k = 0; k < N_VALVE_PINS; ++k) {
        int chamber = k / 2, is_exhaust = k % 2;
        int pin = is_exhaust ? exhaust[chamber] : inflate[chamber];
        char port; int bit;
        if (uno_port_bit(pin, &port, &bit)) { fprintf(stderr, "pneu_sim: bad pin %d\n", pin); return 2; }
        snprintf(pin_names[k], sizeof pin_names[k], "c%d_%s", chamber, is_exhaust ? "exhaust" : "inflate");
        pin_values[k] = 0;
        if (pin_log) fprintf(pin_log, "0.0000,%s,0\n", pin_names[k]);
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit),
                                pin_changed, (void *)(intptr_t)k);
    }

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_t *uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_hook, NULL);

    uart_in_irq = uart_in;
    byte_cycles = (avr_cycle_count_t)((double)avr->frequency * 10.0 / baud);
    avr_cycle_timer_register(avr, byte_cycles, feed_byte, NULL);

    char name[256];
    master_fd = open_pty(link, name, sizeof name);
    if (master_fd < 0) return 2;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    /* Never outlive the process that started us: an orphaned simulator would keep a pty,
     * a temporary directory and a CPU core busy. */
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() == 1) return 2;
    signal(SIGPIPE, SIG_IGN);
    printf("%s\n", name);
    fflush(stdout);

    const avr_cycle_count_t slice = (avr_cycle_count_t)avr->frequency / 1000000 * SLICE_US;
    /* --clock-file: the simulated time (ms) rewritten in place every few wall ms, so a host
     * can wait for simulated time without sending frames (which would feed the heartbeat). */
    int clock_fd = -1;
    if (clock_path) {
        clock_fd = open(clock_path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (clock_fd < 0) { perror("pneu_sim: clock file"); return 2; }
    }
    double last_clock_write = 0;
    if (boot_on_first_byte) {
        struct pollfd p = {master_fd, POLLIN, 0};
        while (!stop_requested && poll(&p, 1, 100) <= 0) {}
        pump_io(uart_in);  /* the first frame enters the UART from the first simulated cycles on */
    }
    /* After the wait: the paced clock must not run flat out to catch up with it. */
    const double t0 = wall_s();
    int rc = 0;
    while (!stop_requested) {
        avr_cycle_count_t target = avr->cycle + slice;
        while (avr->cycle < target) {
            int state = avr_run(avr);
            if (state == cpu_Done || state == cpu_Crashed) {
                fprintf(stderr, "pneu_sim: firmware stopped (state %d) at %.3f ms\n", state, sim_ms());
                rc = 1;
                goto done;
            }
        }
        pump_io(uart_in);
        /* Readers poll the log while the simulation runs: never leave a change buffered. */
        if (pin_log_dirty) {
            fflush(pin_log);
            pin_log_dirty = 0;
        }
        if (clock_fd >= 0 && wall_s() - last_clock_write > 0.003) {
            char text[32];
            int n = snprintf(text, sizeof text, "%16.4f\n", sim_ms());
            if (pwrite(clock_fd, text, (size_t)n, 0) != n) perror("pneu_sim: clock file");
            last_clock_write = wall_s();
        }
        double sim_s = sim_ms() / 1000.0;
        if (duration > 0 && sim_s >= duration) break;
        if (speed > 0) {
            double ahead = sim_s / speed - (wall_s() - t0);
            if (ahead > 0.002) {
                struct timespec ts = {(time_t)ahead, (long)((ahead - (double)(time_t)ahead) * 1e9)};
                nanosleep(&ts, NULL);
            }
        }
    }
done:
    if (pin_log) fclose(pin_log);
    if (link) unlink(link);
    close(master_fd);
    return rc;
}
