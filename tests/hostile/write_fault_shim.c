/* LD_PRELOAD test helper for the "nothing lost" tests (tests/hostile/nothing_lost_test.cpp).
 *
 *   SF_FAULT_DIR=/some/folder   write()s to files under that folder are affected
 *   SF_FAULT_MODE=enospc        they fail with ENOSPC once SF_FAULT_AFTER bytes (default 0) have
 *                               been written to the file: a disk that fills up mid-write
 *   SF_FAULT_MODE=slow          each such write() first sleeps SF_FAULT_SLEEP_MS (default 20):
 *                               keeps a write in progress long enough to interrupt it
 *   SF_FAULT_SLOW_NAME=.v.json.tmp- with mode slow: writes to files whose name starts with
 *                               this sleep SF_FAULT_SLOW_NAME_MS instead (default 1000), so a
 *                               test can interrupt the write of one chosen output
 *   SF_FAULT_CREATED_NAME=.m.stl.tmp-  (any mode, or none) an open(O_CREAT) or mkdir() of a
 *                               name under SF_FAULT_DIR that starts with this sleeps
 *                               SF_FAULT_CREATED_MS (default 1000) right after it succeeded:
 *                               the moment a temporary exists and nothing else happened yet
 *
 * Other files (stdout, stderr, the capture being read) are untouched. Built by the test itself
 * (cc -shared -fPIC) when the build does not provide it. Plain C, no sanitizer runtime. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <sys/stat.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>

typedef ssize_t (*write_fn)(int, const void*, size_t);

/* 0: not under SF_FAULT_DIR; 1: under it; 2: under it and named like SF_FAULT_SLOW_NAME. */
static int under_fault_dir(int fd) {
  const char* dir = getenv("SF_FAULT_DIR");
  if (!dir || !*dir || fd < 0) return 0;
  char link[64], target[PATH_MAX];
  snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
  ssize_t n = readlink(link, target, sizeof target - 1);
  if (n <= 0) return 0;
  target[n] = 0;
  size_t len = strlen(dir);
  while (len > 1 && dir[len - 1] == '/') --len;
  if (!(strncmp(target, dir, len) == 0 && target[len] == '/')) return 0;
  const char* slow = getenv("SF_FAULT_SLOW_NAME");
  const char* base = strrchr(target, '/') + 1;
  return slow && *slow && strncmp(base, slow, strlen(slow)) == 0 ? 2 : 1;
}

/* Sleeps SF_FAULT_CREATED_MS if `path` was just created under SF_FAULT_DIR with a name
 * starting with SF_FAULT_CREATED_NAME. */
static void pause_if_created(const char* path) {
  const char* dir = getenv("SF_FAULT_DIR");
  const char* name = getenv("SF_FAULT_CREATED_NAME");
  if (!dir || !*dir || !name || !*name || !path) return;
  size_t len = strlen(dir);
  while (len > 1 && dir[len - 1] == '/') --len;
  if (!(strncmp(path, dir, len) == 0 && path[len] == '/')) return;
  const char* base = strrchr(path, '/') + 1;
  if (strncmp(base, name, strlen(name)) != 0) return;
  const char* ms = getenv("SF_FAULT_CREATED_MS");
  long m = ms ? atol(ms) : 1000;
  struct timespec ts = {m / 1000, (m % 1000) * 1000000L};
  nanosleep(&ts, 0);
}

typedef int (*open_fn)(const char*, int, ...);
typedef int (*mkdir_fn)(const char*, mode_t);

static int open_and_pause(open_fn* real_slot, const char* sym, const char* path, int flags, va_list ap) {
  if (!*real_slot) *real_slot = (open_fn)dlsym(RTLD_NEXT, sym);
  open_fn real = *real_slot;
  mode_t mode = (flags & O_CREAT) ? (mode_t)va_arg(ap, int) : 0;
  int fd = real(path, flags, mode);
  if (fd >= 0 && (flags & O_CREAT)) pause_if_created(path);
  return fd;
}

int open(const char* path, int flags, ...) {
  va_list ap;
  va_start(ap, flags);
  static open_fn real = 0;
  int fd = open_and_pause(&real, "open", path, flags, ap);
  va_end(ap);
  return fd;
}

int open64(const char* path, int flags, ...) {
  va_list ap;
  va_start(ap, flags);
  static open_fn real = 0;
  int fd = open_and_pause(&real, "open64", path, flags, ap);
  va_end(ap);
  return fd;
}

int mkdir(const char* path, mode_t mode) {
  static mkdir_fn real = 0;
  if (!real) real = (mkdir_fn)dlsym(RTLD_NEXT, "mkdir");
  int r = real(path, mode);
  if (r == 0) pause_if_created(path);
  return r;
}

ssize_t write(int fd, const void* buf, size_t count) {
  static write_fn real = 0;
  if (!real) real = (write_fn)dlsym(RTLD_NEXT, "write");
  int where = under_fault_dir(fd);
  if (where) {
    const char* mode = getenv("SF_FAULT_MODE");
    if (mode && strcmp(mode, "slow") == 0) {
      const char* ms = getenv(where == 2 ? "SF_FAULT_SLOW_NAME_MS" : "SF_FAULT_SLEEP_MS");
      long m = ms ? atol(ms) : (where == 2 ? 1000 : 20);
      struct timespec ts = {m / 1000, (m % 1000) * 1000000L};
      nanosleep(&ts, 0);
      if (count > 65536) count = 65536; /* many small writes: the file grows slowly */
    } else {
      const char* after = getenv("SF_FAULT_AFTER");
      unsigned long long limit = after ? strtoull(after, 0, 10) : 0;
      off_t pos = lseek(fd, 0, SEEK_CUR); /* bytes written so far to this (fresh) file */
      unsigned long long done = pos > 0 ? (unsigned long long)pos : 0;
      if (done >= limit) {
        errno = ENOSPC;
        return -1;
      }
      if (count > limit - done) count = (size_t)(limit - done);
    }
    return real(fd, buf, count);
  }
  return real(fd, buf, count);
}
