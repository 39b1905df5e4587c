/*
 * ptrace_xstate_shim.c: LD_PRELOAD library that lets User-Mode Linux boot on hosts whose XSAVE
 * area is larger than UML's fixed floating-point buffer (CPUs with AVX-512 or AMX).
 *
 * Why it exists: UML saves and restores a guest process's FPU state with
 * PTRACE_GETREGSET/PTRACE_SETREGSET(NT_X86_XSTATE) on a buffer of its own fixed size. The host
 * kernel accepts a short GETREGSET (it truncates), but it rejects any SETREGSET whose length is
 * not the full xstate size with EFAULT, and UML then panics with
 * "userspace - ptrace set fp regs failed, errno = 14". No library does this; it is written by hand.
 *
 * What it does: it wraps ptrace(). It learns the host's full xstate size once, with one
 * GETREGSET on a large buffer. Every short GETREGSET/SETREGSET of NT_X86_XSTATE is widened to
 * the full size: a GET reads the full state into a full-size buffer and copies UML's prefix out;
 * a SET copies UML's prefix into a full-size buffer and writes the whole of it.
 *
 * The full-size buffer is kept per UML buffer address, not only per traced pid: UML passes the
 * save area of the guest thread it is switching (current->thread.regs.fp), and several guest
 * threads of one address space share one traced host pid. Keying by that address keeps each guest
 * thread's AVX-512/AMX tail (the part beyond UML's prefix) its own across context switches. A SET
 * from a buffer never seen by a GET (a freshly forked thread, or the table is full) first reads
 * the traced pid's current full state, which is what a partial write would mean.
 *
 * Everything else goes to the real ptrace() unchanged. Set VCAN_SHIM_DEBUG=1 to print the sizes.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

#define PROBE_SIZE (64 * 1024) /* larger than any x86 XSAVE area so far (AMX: about 11 KiB) */
#define SLOTS 4096             /* guest threads remembered; more fall back to a fresh read */

typedef long (*ptrace_fn)(enum __ptrace_request, pid_t, void *, void *);

struct slot {
    void *key;     /* UML's buffer address */
    char *full;    /* full-size xstate of that guest thread */
    int valid;     /* full holds a state read by GETREGSET */
};

static ptrace_fn real_ptrace;
static size_t full_size; /* 0 until learned */
static struct slot slots[SLOTS];
static char *scratch;    /* for SETs that cannot use a slot */
static int lock_word;
static int debug = -1;

static void say(const char *fmt, ...)
{
    char line[256];
    va_list ap;
    if (debug < 0) {
        const char *v = getenv("VCAN_SHIM_DEBUG");
        debug = v != NULL && v[0] == '1';
    }
    if (!debug)
        return;
    va_start(ap, fmt);
    int n = vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    if (n > 0)
        (void)!write(2, line, (size_t)n < sizeof line ? (size_t)n : sizeof line - 1);
}

static void *grab(size_t n)
{
    void *p = mmap(NULL, n, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    return p == MAP_FAILED ? NULL : p;
}

static int try_lock(void) { return __atomic_exchange_n(&lock_word, 1, __ATOMIC_ACQUIRE) == 0; }
static void unlock(void) { __atomic_store_n(&lock_word, 0, __ATOMIC_RELEASE); }

/* Learn the host's full xstate size from the kernel itself, once. */
static int learn_size(pid_t pid)
{
    if (full_size)
        return 1;
    char *probe = grab(PROBE_SIZE);
    if (probe == NULL)
        return 0;
    struct iovec iov = {probe, PROBE_SIZE};
    if (real_ptrace(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov) == 0 && iov.iov_len > 0) {
        full_size = iov.iov_len;
        scratch = probe;
        say("ptrace_xstate_shim: host xstate size %zu bytes\n", full_size);
        return 1;
    }
    munmap(probe, PROBE_SIZE);
    return 0;
}

/* The slot of a UML buffer address; create it if asked. NULL if the table is full. */
static struct slot *find(void *key, int create)
{
    size_t h = ((uintptr_t)key >> 4) * 0x9E3779B97F4A7C15ull % SLOTS;
    for (size_t i = 0; i < SLOTS; i++) {
        struct slot *s = &slots[(h + i) % SLOTS];
        if (s->key == key)
            return s;
        if (s->key == NULL) {
            if (!create)
                return NULL;
            s->full = grab(full_size);
            if (s->full == NULL)
                return NULL;
            s->key = key;
            s->valid = 0;
            return s;
        }
    }
    return NULL;
}

static long widened(enum __ptrace_request req, pid_t pid, struct iovec *uml)
{
    size_t want = uml->iov_len;
    int locked = try_lock(); /* never wait: fall back to the scratch-free path instead */
    struct slot *s = locked ? find(uml->iov_base, 1) : NULL;
    char *buf = s != NULL ? s->full : (locked ? scratch : NULL);
    char *own = NULL;
    long rc;
    if (buf == NULL) {
        own = grab(full_size);
        if (own == NULL) {
            if (locked)
                unlock();
            errno = ENOMEM;
            return -1;
        }
        buf = own;
    }
    struct iovec iov = {buf, full_size};
    if (req == PTRACE_GETREGSET) {
        rc = real_ptrace(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov);
        if (rc == 0) {
            size_t n = iov.iov_len < want ? iov.iov_len : want;
            memcpy(uml->iov_base, buf, n);
            uml->iov_len = n;
            if (s != NULL)
                s->valid = 1;
        }
    } else {
        rc = 0;
        if (s == NULL || !s->valid) {
            /* no state of this guest thread kept: start from the tracee's current one */
            rc = real_ptrace(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov);
            iov.iov_len = full_size;
        }
        if (rc == 0) {
            memcpy(buf, uml->iov_base, want);
            rc = real_ptrace(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, &iov);
        }
    }
    int saved = errno;
    if (own != NULL)
        munmap(own, full_size);
    if (locked)
        unlock();
    errno = saved;
    return rc;
}

long ptrace(enum __ptrace_request req, ...)
{
    va_list ap;
    va_start(ap, req);
    pid_t pid = va_arg(ap, pid_t);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);
    if (real_ptrace == NULL)
        real_ptrace = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
    if ((req == PTRACE_GETREGSET || req == PTRACE_SETREGSET) &&
        (uintptr_t)addr == NT_X86_XSTATE && data != NULL) {
        struct iovec *uml = data;
        if (learn_size(pid) && uml->iov_len < full_size) {
            static int told;
            if (!told) {
                told = 1;
                say("ptrace_xstate_shim: widening %zu-byte xstate transfers to %zu\n",
                    uml->iov_len, full_size);
            }
            return widened(req, pid, uml);
        }
    }
    return real_ptrace(req, pid, addr, data);
}
