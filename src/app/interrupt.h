#pragma once
// SIGINT and SIGTERM stop a long run cleanly: the handler only records the signal, and the frame
// loop looks at it between frames, so the frame being rendered is finished and written whole,
// the statistics so far are flushed, and the process exits 128 + the signal (130 or 143). A
// second signal is not caught: it ends the process at once, as the user asked twice.
namespace dr::app {

// Installs the handlers (once; later calls do nothing).
void catch_interrupts();

// The signal received since catch_interrupts(), or 0.
int interrupt_signal();

// The conventional exit status after a signal: 128 + its number.
inline int exit_status_for_signal(int signal) {
    return 128 + signal;
}

}  // namespace dr::app
