#include "app/interrupt.h"

#include <atomic>
#include <csignal>

namespace dr::app {

namespace {

// Lock-free, so safe to store to from a signal handler.
std::atomic<int> received{0};
static_assert(std::atomic<int>::is_always_lock_free);

void record_signal(int signal) {
    received.store(signal);
}

}  // namespace

void catch_interrupts() {
    static const bool once = [] {
        struct sigaction action {};
        action.sa_handler = record_signal;
        sigemptyset(&action.sa_mask);
        // SA_RESETHAND: the next signal takes the default action, ending the process.
        action.sa_flags = SA_RESETHAND | SA_RESTART;
        sigaction(SIGINT, &action, nullptr);
        sigaction(SIGTERM, &action, nullptr);
        return true;
    }();
    (void)once;
}

int interrupt_signal() {
    return received.load();
}

}  // namespace dr::app
