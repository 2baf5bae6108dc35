// Makes Debian's absl::Mutex visible to ThreadSanitizer (scripts/sanitize tsan preloads this).
//
// Debian 12's abseil is not built with -fsanitize=thread, so TSan sees neither the locking
// inside absl::Mutex (atomics and futexes in uninstrumented code) nor the happens-before edges
// it creates, and reports every access to data an absl::Mutex guards as a race. This library
// interposes the exported absl::Mutex / absl::CondVar entry points (their mangled names, see
// `nm -D libabsl_synchronization.so`), calls the real ones through dlsym(RTLD_NEXT), and tells
// TSan about each edge with its public annotations: __tsan_release(mutex) before a lock is
// given up, __tsan_acquire(mutex) once it is held. A Condition is evaluated by absl under the
// lock, possibly on the thread that unlocks, so the wrapped Condition acquires before it runs
// the caller's predicate. Only for the TSan build: nothing else links or preloads it.

#include <dlfcn.h>

#include <cstdio>
#include <cstdlib>

#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

extern "C" void __tsan_acquire(void* addr) __attribute__((weak));
extern "C" void __tsan_release(void* addr) __attribute__((weak));

namespace {

void Acquire(void* mu) {
  if (__tsan_acquire != nullptr) __tsan_acquire(mu);
}
void Release(void* mu) {
  if (__tsan_release != nullptr) __tsan_release(mu);
}

template <typename Fn>
Fn Real(const char* name) {
  void* f = dlsym(RTLD_NEXT, name);
  if (f == nullptr) {
    std::fprintf(stderr, "absl_mutex_annotations: %s not found\n", name);
    std::abort();
  }
  return reinterpret_cast<Fn>(f);
}

// The caller's condition, evaluated as a critical section of the mutex it guards: absl runs
// it under the lock (on whichever thread holds it) and may then give the lock up internally,
// so the evaluation acquires before and releases after.
struct Guarded {
  const absl::Condition* inner;
  void* mu;
};
bool EvalAcquiring(void* arg) {
  auto* g = static_cast<Guarded*>(arg);
  Acquire(g->mu);
  const bool met = g->inner->Eval();
  Release(g->mu);
  return met;
}

using absl::Condition;
using absl::Duration;
using absl::Time;
using Mu = void;  // absl::Mutex*, passed as the member functions' `this`
using Cv = void;  // absl::CondVar*

}  // namespace

// The Itanium C++ ABI passes `this` as the first argument; the names are the exported symbols
// of libabsl_synchronization.so.20220623 (inline namespace debian3).
extern "C" {

#define CLASP_REAL(sym, type) static const auto real = Real<type>(#sym)

void _ZN4absl7debian35Mutex4LockEv(Mu* mu) {
  CLASP_REAL(_ZN4absl7debian35Mutex4LockEv, void (*)(Mu*));
  real(mu);
  Acquire(mu);
}
void _ZN4absl7debian35Mutex6UnlockEv(Mu* mu) {
  CLASP_REAL(_ZN4absl7debian35Mutex6UnlockEv, void (*)(Mu*));
  Release(mu);
  real(mu);
}
void _ZN4absl7debian35Mutex10ReaderLockEv(Mu* mu) {
  CLASP_REAL(_ZN4absl7debian35Mutex10ReaderLockEv, void (*)(Mu*));
  real(mu);
  Acquire(mu);
}
void _ZN4absl7debian35Mutex12ReaderUnlockEv(Mu* mu) {
  CLASP_REAL(_ZN4absl7debian35Mutex12ReaderUnlockEv, void (*)(Mu*));
  Release(mu);
  real(mu);
}
bool _ZN4absl7debian35Mutex7TryLockEv(Mu* mu) {
  CLASP_REAL(_ZN4absl7debian35Mutex7TryLockEv, bool (*)(Mu*));
  const bool locked = real(mu);
  if (locked) Acquire(mu);
  return locked;
}
bool _ZN4absl7debian35Mutex13ReaderTryLockEv(Mu* mu) {
  CLASP_REAL(_ZN4absl7debian35Mutex13ReaderTryLockEv, bool (*)(Mu*));
  const bool locked = real(mu);
  if (locked) Acquire(mu);
  return locked;
}

// Await*: the lock is given up while waiting and held again on return.
void _ZN4absl7debian35Mutex5AwaitERKNS0_9ConditionE(Mu* mu, const Condition& cond) {
  CLASP_REAL(_ZN4absl7debian35Mutex5AwaitERKNS0_9ConditionE, void (*)(Mu*, const Condition&));
  Guarded g{&cond, mu};
  const Condition wrapped(&EvalAcquiring, &g);
  Release(mu);
  real(mu, wrapped);
  Acquire(mu);
}
bool _ZN4absl7debian35Mutex16AwaitWithTimeoutERKNS0_9ConditionENS0_8DurationE(Mu* mu,
                                                                              const Condition& cond,
                                                                              Duration timeout) {
  CLASP_REAL(_ZN4absl7debian35Mutex16AwaitWithTimeoutERKNS0_9ConditionENS0_8DurationE,
             bool (*)(Mu*, const Condition&, Duration));
  Guarded g{&cond, mu};
  const Condition wrapped(&EvalAcquiring, &g);
  Release(mu);
  const bool met = real(mu, wrapped, timeout);
  Acquire(mu);
  return met;
}
bool _ZN4absl7debian35Mutex17AwaitWithDeadlineERKNS0_9ConditionENS0_4TimeE(Mu* mu,
                                                                           const Condition& cond,
                                                                           Time deadline) {
  CLASP_REAL(_ZN4absl7debian35Mutex17AwaitWithDeadlineERKNS0_9ConditionENS0_4TimeE,
             bool (*)(Mu*, const Condition&, Time));
  Guarded g{&cond, mu};
  const Condition wrapped(&EvalAcquiring, &g);
  Release(mu);
  const bool met = real(mu, wrapped, deadline);
  Acquire(mu);
  return met;
}

// LockWhen*: not held on entry, held on return.
void _ZN4absl7debian35Mutex8LockWhenERKNS0_9ConditionE(Mu* mu, const Condition& cond) {
  CLASP_REAL(_ZN4absl7debian35Mutex8LockWhenERKNS0_9ConditionE, void (*)(Mu*, const Condition&));
  Guarded g{&cond, mu};
  const Condition wrapped(&EvalAcquiring, &g);
  real(mu, wrapped);
  Acquire(mu);
}
void _ZN4absl7debian35Mutex14ReaderLockWhenERKNS0_9ConditionE(Mu* mu, const Condition& cond) {
  CLASP_REAL(_ZN4absl7debian35Mutex14ReaderLockWhenERKNS0_9ConditionE,
             void (*)(Mu*, const Condition&));
  Guarded g{&cond, mu};
  const Condition wrapped(&EvalAcquiring, &g);
  real(mu, wrapped);
  Acquire(mu);
}
bool _ZN4absl7debian35Mutex19LockWhenWithTimeoutERKNS0_9ConditionENS0_8DurationE(
    Mu* mu, const Condition& cond, Duration timeout) {
  CLASP_REAL(_ZN4absl7debian35Mutex19LockWhenWithTimeoutERKNS0_9ConditionENS0_8DurationE,
             bool (*)(Mu*, const Condition&, Duration));
  Guarded g{&cond, mu};
  const Condition wrapped(&EvalAcquiring, &g);
  const bool met = real(mu, wrapped, timeout);
  Acquire(mu);
  return met;
}
bool _ZN4absl7debian35Mutex20LockWhenWithDeadlineERKNS0_9ConditionENS0_4TimeE(Mu* mu,
                                                                              const Condition& cond,
                                                                              Time deadline) {
  CLASP_REAL(_ZN4absl7debian35Mutex20LockWhenWithDeadlineERKNS0_9ConditionENS0_4TimeE,
             bool (*)(Mu*, const Condition&, Time));
  Guarded g{&cond, mu};
  const Condition wrapped(&EvalAcquiring, &g);
  const bool met = real(mu, wrapped, deadline);
  Acquire(mu);
  return met;
}

// CondVar waits give up `mu` and hold it again on return.
void _ZN4absl7debian37CondVar4WaitEPNS0_5MutexE(Cv* cv, Mu* mu) {
  CLASP_REAL(_ZN4absl7debian37CondVar4WaitEPNS0_5MutexE, void (*)(Cv*, Mu*));
  Release(mu);
  real(cv, mu);
  Acquire(mu);
}
bool _ZN4absl7debian37CondVar15WaitWithTimeoutEPNS0_5MutexENS0_8DurationE(Cv* cv, Mu* mu,
                                                                          Duration timeout) {
  CLASP_REAL(_ZN4absl7debian37CondVar15WaitWithTimeoutEPNS0_5MutexENS0_8DurationE,
             bool (*)(Cv*, Mu*, Duration));
  Release(mu);
  const bool timed_out = real(cv, mu, timeout);
  Acquire(mu);
  return timed_out;
}
bool _ZN4absl7debian37CondVar16WaitWithDeadlineEPNS0_5MutexENS0_4TimeE(Cv* cv, Mu* mu,
                                                                       Time deadline) {
  CLASP_REAL(_ZN4absl7debian37CondVar16WaitWithDeadlineEPNS0_5MutexENS0_4TimeE,
             bool (*)(Cv*, Mu*, Time));
  Release(mu);
  const bool timed_out = real(cv, mu, deadline);
  Acquire(mu);
  return timed_out;
}

#undef CLASP_REAL

}  // extern "C"
