/*
 * ibis_sim: runs the IBIS firmware ELF in simavr (ATmega328P, 16 MHz) with its UART on a
 * pseudo-terminal at a path the caller chooses, paced to wall-clock time (never faster).
 *
 *   ibis_sim --elf FIRMWARE.elf --pty PATH [--speed FACTOR] [--paused]
 *
 * The UART goes through simavr's uart_pty part; PATH becomes a symlink to its pty (the part's own
 * fixed /tmp/simavr-uart0 link would collide between parallel runs, so it is removed again when it
 * is ours). stdin/stdout form a line-based control channel, with every time given in simulated CPU
 * cycles (16 per microsecond):
 *
 *   out  READY <pty path> <cycles per second>       once the pty exists
 *   out  W <cycle> <pin> <width cycles>             a servo pin's pulse width changed (pins 6, 9, 10,
 *                                                   11), stamped at the pulse's falling edge
 *   out  RX <cycle>                                 a '\n' entered the AVR's UART receiver
 *   out  T <cycle>                                  answer to "time"
 *   out  WIDTHS <cycle> <w6> <w9> <w10> <w11> <w13> answer to "widths": last high time on each pin
 *   out  MAXW <cycle> <w6> <w9> <w10> <w11> <w13>   answer to "maxwidths": longest high time on each
 *                                                   pin since the last "maxwidths"
 *   in   go                                         start a --paused run
 *   in   pin <A0..A5> <0|1>                         drive a pedal input pin
 *   in   time | widths | maxwidths | quit
 *
 * The run ends on "quit", on end of stdin, on SIGTERM/SIGINT, or when the AVR stops.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "parts/uart_pty.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

enum { kFrequencyHz = 16000000 };

/* Watched pins in the order of the WIDTHS and MAXW lines: Arduino pin, port, bit, and whether
 * width changes are reported as W events (the servo pins; pin 13 is the LED, which a firmware
 * built with -DIBIS_LOOP_PROBE toggles on every pass of its loop). */
static const struct { int arduino_pin; char port; int bit; int events; } kServoPins[] = {
    {6, 'D', 6, 1}, {9, 'B', 1, 1}, {10, 'B', 2, 1}, {11, 'B', 3, 1}, {13, 'B', 5, 0},
};
enum { kServoPinCount = sizeof kServoPins / sizeof kServoPins[0] };

static avr_t *avr;
static uart_pty_t uart_pty;
static const char *pty_link;
static volatile sig_atomic_t stop_requested;

static avr_cycle_count_t rise_cycle[kServoPinCount];
static int pin_high[kServoPinCount];
static avr_cycle_count_t last_width[kServoPinCount];
static avr_cycle_count_t max_width[kServoPinCount];

static void on_servo_pin(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    const int i = (int)(intptr_t)param;
    if (value && !pin_high[i]) {
        rise_cycle[i] = avr->cycle;
        pin_high[i] = 1;
    } else if (!value && pin_high[i]) {
        pin_high[i] = 0;
        const avr_cycle_count_t width = avr->cycle - rise_cycle[i];
        if (width > max_width[i]) max_width[i] = width;
        if (width != last_width[i] && kServoPins[i].events) {
            printf("W %llu %d %llu\n", (unsigned long long)avr->cycle, kServoPins[i].arduino_pin,
                   (unsigned long long)width);
        }
        last_width[i] = width;
    }
}

static void on_uart_input(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    (void)param;
    if ((value & 0xFF) == '\n') printf("RX %llu\n", (unsigned long long)avr->cycle);
}

static void remove_links(void) {
    if (pty_link) unlink(pty_link);
}

static void on_signal(int signo) {
    (void)signo;
    stop_requested = 1;
}

static double wall_seconds(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static int drive_pedal(const char *name, int value) {
    /* A0..A5 are PC0..PC5 on the ATmega328P. */
    if (name[0] != 'A' || name[1] < '0' || name[1] > '5' || name[2]) return -1;
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), name[1] - '0'), value ? 1 : 0);
    return 0;
}

/* Handles one control line; returns 0 to go on, 1 to quit. */
static int handle_command(char *line, int *running) {
    char name[8];
    int value;
    line[strcspn(line, "\r\n")] = 0;
    if (!strcmp(line, "go")) {
        *running = 1;
    } else if (!strcmp(line, "quit")) {
        return 1;
    } else if (!strcmp(line, "time")) {
        printf("T %llu\n", (unsigned long long)avr->cycle);
    } else if (!strcmp(line, "widths")) {
        printf("WIDTHS %llu", (unsigned long long)avr->cycle);
        for (int i = 0; i < kServoPinCount; ++i) printf(" %llu", (unsigned long long)last_width[i]);
        printf("\n");
    } else if (!strcmp(line, "maxwidths")) {
        printf("MAXW %llu", (unsigned long long)avr->cycle);
        for (int i = 0; i < kServoPinCount; ++i) {
            printf(" %llu", (unsigned long long)max_width[i]);
            max_width[i] = 0;
        }
        printf("\n");
    } else if (sscanf(line, "pin %7s %d", name, &value) == 2 && drive_pedal(name, value) == 0) {
        /* driven */
    } else if (line[0]) {
        printf("ERROR unknown command: %s\n", line);
    }
    return 0;
}

/* Reads whatever control input is waiting; returns 1 when the run should end. */
static int poll_control(int timeout_ms, int *running) {
    static char buffer[512];
    static size_t used;
    struct pollfd pfd = {.fd = STDIN_FILENO, .events = POLLIN};
    if (poll(&pfd, 1, timeout_ms) <= 0) return 0;
    const ssize_t n = read(STDIN_FILENO, buffer + used, sizeof buffer - 1 - used);
    if (n <= 0) return 1; /* the parent went away */
    used += (size_t)n;
    char *start = buffer;
    char *newline;
    while ((newline = memchr(start, '\n', used - (size_t)(start - buffer)))) {
        *newline = 0;
        if (handle_command(start, running)) return 1;
        start = newline + 1;
    }
    used -= (size_t)(start - buffer);
    memmove(buffer, start, used);
    if (used == sizeof buffer - 1) used = 0; /* an endless line: drop it */
    return 0;
}

static void usage(void) {
    fprintf(stderr, "usage: ibis_sim --elf FIRMWARE.elf --pty PATH [--speed FACTOR] [--paused]\n");
}

int main(int argc, char **argv) {
    const char *elf_path = NULL;
    double speed = 1.0;
    int running = 1;
    static const struct option options[] = {
        {"elf", required_argument, NULL, 'e'},   {"pty", required_argument, NULL, 'p'},
        {"speed", required_argument, NULL, 's'}, {"paused", no_argument, NULL, 'w'},
        {NULL, 0, NULL, 0},
    };
    int opt;
    while ((opt = getopt_long(argc, argv, "", options, NULL)) != -1) {
        switch (opt) {
            case 'e': elf_path = optarg; break;
            case 'p': pty_link = optarg; break;
            case 's': speed = atof(optarg); break;
            case 'w': running = 0; break;
            default: usage(); return 2;
        }
    }
    if (!elf_path || !pty_link || speed <= 0) {
        usage();
        return 2;
    }
    setvbuf(stdout, NULL, _IOLBF, 0);

    elf_firmware_t firmware;
    memset(&firmware, 0, sizeof firmware);
    if (elf_read_firmware(elf_path, &firmware) != 0) {
        fprintf(stderr, "ibis_sim: cannot read the firmware ELF %s\n", elf_path);
        return 1;
    }
    strcpy(firmware.mmcu, "atmega328p");
    firmware.frequency = kFrequencyHz;
    avr = avr_make_mcu_by_name(firmware.mmcu);
    if (!avr) {
        fprintf(stderr, "ibis_sim: simavr has no %s core\n", firmware.mmcu);
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &firmware);
    avr->frequency = kFrequencyHz;

    uart_pty_init(avr, &uart_pty);
    uart_pty_connect(&uart_pty, '0');
    /* Pacing is ours: no sleeping in simavr's UART status reads, no stdio echo. */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);

    const char *slave = uart_pty.port[0].slavename;
    char fixed_target[256];
    const ssize_t target_len = readlink("/tmp/simavr-uart0", fixed_target, sizeof fixed_target - 1);
    if (target_len > 0) {
        fixed_target[target_len] = 0;
        if (!strcmp(fixed_target, slave)) unlink("/tmp/simavr-uart0");
    }
    unlink(pty_link);
    if (symlink(slave, pty_link) != 0) {
        fprintf(stderr, "ibis_sim: cannot link %s to %s: %s\n", pty_link, slave, strerror(errno));
        return 1;
    }
    atexit(remove_links);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);

    for (int i = 0; i < kServoPinCount; ++i) {
        avr_irq_register_notify(
            avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(kServoPins[i].port), kServoPins[i].bit),
            on_servo_pin, (void *)(intptr_t)i);
    }
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                            on_uart_input, NULL);
    printf("READY %s %d\n", pty_link, kFrequencyHz);

    while (!running && !stop_requested) {
        if (poll_control(50, &running)) return 0;
    }

    /* Keep simulated time level with wall time (times `speed`), checking every 0.5 ms simulated.
     * Never faster: when this process is starved of CPU it falls behind and stays behind, rather
     * than sprinting to catch up, which would squeeze the host's wall-clock spacing of frames (its
     * heartbeats) into less simulated time than the host meant. */
    const avr_cycle_count_t slice = kFrequencyHz / 2000;
    avr_cycle_count_t base_cycle = avr->cycle;
    double base_wall = wall_seconds();
    avr_cycle_count_t next_check = avr->cycle + slice;
    while (!stop_requested) {
        const int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            printf("STOPPED %llu %s\n", (unsigned long long)avr->cycle,
                   state == cpu_Done ? "done" : "crashed");
            break;
        }
        if (avr->cycle < next_check) continue;
        next_check = avr->cycle + slice;
        const double now_wall = wall_seconds();
        const double sim_s = (double)(avr->cycle - base_cycle) / kFrequencyHz / speed;
        const double ahead_s = sim_s - (now_wall - base_wall);
        if (ahead_s < -0.002) {
            base_cycle = avr->cycle;
            base_wall = now_wall;
        }
        const int wait_ms = ahead_s > 0.001 ? (int)(ahead_s * 1000) : 0;
        if (poll_control(wait_ms, &running)) break;
    }
    /* No uart_pty_stop(): its thread may sit in a write to a pty nobody reads, and joining it would
     * hang; exiting ends the thread. */
    return 0;
}
