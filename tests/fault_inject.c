/* @file fault_inject.c
 * @brief An LD_PRELOAD shim for the fault-injection tests (issue 24,
 * tests/fault_test.py): a full disk and a failing disk, seen by mvis as the
 * kernel would report them.
 *
 * MVIS_FAULT_ENOSPC_AT=N   writes to files opened by path fail with ENOSPC
 *                          once N bytes have been written to them in all
 *                          (the write that crosses N is cut short at N, as
 *                          a filling disk does, and the next one fails).
 * MVIS_FAULT_EIO_PATH=S    reads from files whose path contains S fail with
 * MVIS_FAULT_EIO_AT=N      EIO when they reach byte offset N (default 0).
 * MVIS_FAULT_LOG=PATH      appends one line per injected fault (the test
 *                          checks that the fault was hit at all).
 *
 * Covers write, pwrite, writev and fwrite (HDF5's sec2 driver, libstdc++'s
 * filebuf, stdio) and read, pread, readv and fread. Only files opened by path
 * count: pipes, stdout and stderr never fail, so the error message the test
 * reads gets out. Not thread-safe in its bookkeeping beyond what the C11
 * atomics give, which is enough: the test only asks that some write fails.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

enum { kMaxFd = 65536 };
/* per descriptor: 1 = opened by path (writes count), 2 = also an EIO file */
static unsigned char g_fd_kind[kMaxFd];
static atomic_llong g_written;
static long long g_enospc_at = -1;
static long long g_eio_at = 0;
static const char* g_eio_path;
static const char* g_log;

static void* next_symbol(const char* name) {
  void* f = dlsym(RTLD_NEXT, name);
  if (!f) {
    fputs("fault_inject: a libc symbol is missing\n", stderr);
    abort();
  }
  return f;
}
#define REAL(ret, name, ...)                               \
  static ret (*real_##name)(__VA_ARGS__);                  \
  if (!real_##name) real_##name = next_symbol(#name)

__attribute__((constructor)) static void fault_init(void) {
  const char* s = getenv("MVIS_FAULT_ENOSPC_AT");
  if (s && *s) g_enospc_at = atoll(s);
  g_eio_path = getenv("MVIS_FAULT_EIO_PATH");
  if (g_eio_path && !*g_eio_path) g_eio_path = NULL;
  s = getenv("MVIS_FAULT_EIO_AT");
  if (s && *s) g_eio_at = atoll(s);
  g_log = getenv("MVIS_FAULT_LOG");
}

static void log_fault(const char* what, int fd, long long at) {
  if (!g_log) return;
  REAL(int, open, const char*, int, ...);
  REAL(ssize_t, write, int, const void*, size_t);
  int lf = real_open(g_log, O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (lf < 0) return;
  char line[128];
  int n = snprintf(line, sizeof line, "%s fd %d at %lld\n", what, fd, at);
  if (n > 0) (void)!real_write(lf, line, (size_t)n);
  close(lf);
}

static void track(int fd, const char* path) {
  if (fd < 0 || fd >= kMaxFd) return;
  g_fd_kind[fd] = (unsigned char)(1 + (g_eio_path && path && strstr(path, g_eio_path) != NULL));
}

/* How many of `count` bytes a write to fd may put on the disk; -1 with
 * errno = ENOSPC when none. */
static ssize_t allowed(int fd, size_t count) {
  if (g_enospc_at < 0 || fd < 0 || fd >= kMaxFd || !g_fd_kind[fd] || count == 0) return (ssize_t)count;
  long long before = atomic_fetch_add(&g_written, (long long)count);
  if (before + (long long)count <= g_enospc_at) return (ssize_t)count;
  if (before < g_enospc_at) {  /* the disk fills up inside this write */
    atomic_fetch_sub(&g_written, before + (long long)count - g_enospc_at);
    log_fault("short write", fd, before);
    return (ssize_t)(g_enospc_at - before);
  }
  atomic_fetch_sub(&g_written, (long long)count);
  log_fault("ENOSPC", fd, before);
  errno = ENOSPC;
  return -1;
}

static int read_fails(int fd, long long offset, size_t count) {
  if (fd < 0 || fd >= kMaxFd || g_fd_kind[fd] != 2 || count == 0) return 0;
  if (offset + (long long)count <= g_eio_at) return 0;
  log_fault("EIO", fd, offset);
  errno = EIO;
  return 1;
}

static int open_impl(int (*real)(const char*, int, ...), const char* path, int flags, mode_t mode) {
  int fd = real(path, flags, mode);
  track(fd, path);
  return fd;
}

int open(const char* path, int flags, ...) {
  REAL(int, open, const char*, int, ...);
  va_list ap;
  va_start(ap, flags);
  mode_t mode = (flags & (O_CREAT | O_TMPFILE)) ? va_arg(ap, mode_t) : 0;
  va_end(ap);
  return open_impl(real_open, path, flags, mode);
}
int open64(const char* path, int flags, ...) {
  REAL(int, open64, const char*, int, ...);
  va_list ap;
  va_start(ap, flags);
  mode_t mode = (flags & (O_CREAT | O_TMPFILE)) ? va_arg(ap, mode_t) : 0;
  va_end(ap);
  return open_impl(real_open64, path, flags, mode);
}
int openat(int dirfd, const char* path, int flags, ...) {
  REAL(int, openat, int, const char*, int, ...);
  va_list ap;
  va_start(ap, flags);
  mode_t mode = (flags & (O_CREAT | O_TMPFILE)) ? va_arg(ap, mode_t) : 0;
  va_end(ap);
  int fd = real_openat(dirfd, path, flags, mode);
  track(fd, path);
  return fd;
}
int creat(const char* path, mode_t mode) { return open(path, O_CREAT | O_WRONLY | O_TRUNC, mode); }
FILE* fopen(const char* path, const char* how) {
  REAL(FILE*, fopen, const char*, const char*);
  FILE* f = real_fopen(path, how);
  if (f) track(fileno(f), path);
  return f;
}
FILE* fopen64(const char* path, const char* how) {
  REAL(FILE*, fopen64, const char*, const char*);
  FILE* f = real_fopen64(path, how);
  if (f) track(fileno(f), path);
  return f;
}
int close(int fd) {
  REAL(int, close, int);
  if (fd >= 0 && fd < kMaxFd) g_fd_kind[fd] = 0;
  return real_close(fd);
}
int fclose(FILE* f) {
  REAL(int, fclose, FILE*);
  int fd = fileno(f);
  if (fd >= 0 && fd < kMaxFd) g_fd_kind[fd] = 0;
  return real_fclose(f);
}

ssize_t write(int fd, const void* buf, size_t count) {
  REAL(ssize_t, write, int, const void*, size_t);
  ssize_t n = allowed(fd, count);
  return n < 0 ? -1 : real_write(fd, buf, (size_t)n);
}
ssize_t pwrite(int fd, const void* buf, size_t count, off_t offset) {
  REAL(ssize_t, pwrite, int, const void*, size_t, off_t);
  ssize_t n = allowed(fd, count);
  return n < 0 ? -1 : real_pwrite(fd, buf, (size_t)n, offset);
}
ssize_t pwrite64(int fd, const void* buf, size_t count, off_t offset) {
  REAL(ssize_t, pwrite64, int, const void*, size_t, off_t);
  ssize_t n = allowed(fd, count);
  return n < 0 ? -1 : real_pwrite64(fd, buf, (size_t)n, offset);
}
ssize_t writev(int fd, const struct iovec* iov, int iovcnt) {
  REAL(ssize_t, writev, int, const struct iovec*, int);
  size_t total = 0;
  for (int k = 0; k < iovcnt; ++k) total += iov[k].iov_len;
  ssize_t n = allowed(fd, total);
  if (n < 0) return -1;
  if ((size_t)n == total) return real_writev(fd, iov, iovcnt);
  /* cut short: write the first n bytes only */
  ssize_t done = 0;
  REAL(ssize_t, write, int, const void*, size_t);
  for (int k = 0; k < iovcnt && done < n; ++k) {
    size_t part = iov[k].iov_len < (size_t)(n - done) ? iov[k].iov_len : (size_t)(n - done);
    ssize_t w = real_write(fd, iov[k].iov_base, part);
    if (w < 0) return done ? done : -1;
    done += w;
  }
  return done;
}
size_t fwrite(const void* buf, size_t size, size_t nmemb, FILE* f) {
  REAL(size_t, fwrite, const void*, size_t, size_t, FILE*);
  if (size == 0 || nmemb == 0) return 0;
  ssize_t n = allowed(fileno(f), size * nmemb);
  if (n < 0) return 0;
  return real_fwrite(buf, size, (size_t)n / size, f);
}

ssize_t read(int fd, void* buf, size_t count) {
  REAL(ssize_t, read, int, void*, size_t);
  if (fd >= 0 && fd < kMaxFd && g_fd_kind[fd] == 2 && read_fails(fd, (long long)lseek(fd, 0, SEEK_CUR), count))
    return -1;
  return real_read(fd, buf, count);
}
ssize_t pread(int fd, void* buf, size_t count, off_t offset) {
  REAL(ssize_t, pread, int, void*, size_t, off_t);
  if (read_fails(fd, (long long)offset, count)) return -1;
  return real_pread(fd, buf, count, offset);
}
ssize_t pread64(int fd, void* buf, size_t count, off_t offset) {
  REAL(ssize_t, pread64, int, void*, size_t, off_t);
  if (read_fails(fd, (long long)offset, count)) return -1;
  return real_pread64(fd, buf, count, offset);
}
ssize_t readv(int fd, const struct iovec* iov, int iovcnt) {
  REAL(ssize_t, readv, int, const struct iovec*, int);
  size_t total = 0;
  for (int k = 0; k < iovcnt; ++k) total += iov[k].iov_len;
  if (fd >= 0 && fd < kMaxFd && g_fd_kind[fd] == 2 && read_fails(fd, (long long)lseek(fd, 0, SEEK_CUR), total))
    return -1;
  return real_readv(fd, iov, iovcnt);
}
size_t fread(void* buf, size_t size, size_t nmemb, FILE* f) {
  REAL(size_t, fread, void*, size_t, size_t, FILE*);
  int fd = fileno(f);
  if (size && nmemb && fd >= 0 && fd < kMaxFd && g_fd_kind[fd] == 2 &&
      read_fails(fd, (long long)ftello(f), size * nmemb))
    return 0;
  return real_fread(buf, size, nmemb, f);
}
