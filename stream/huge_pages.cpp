#include "stream/huge_pages.h"

#include <cstdint>
#include <cstdlib>
#include <cstring>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace mvis {

namespace {
constexpr size_t kHuge = size_t{2} << 20;

bool huge_pages_wanted() {
  static const bool wanted = [] {
    const char* v = std::getenv("MVIS_NO_HUGE_PAGES");
    return !(v && *v && std::strcmp(v, "0") != 0);
  }();
  return wanted;
}

size_t whole_pages(size_t bytes) { return (bytes + kHuge - 1) / kHuge * kHuge; }
}  // namespace

void advise_huge_pages(const void* p, size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  if (!p || bytes < kHuge || !huge_pages_wanted()) return;
  const uintptr_t a = reinterpret_cast<uintptr_t>(p);
  const uintptr_t lo = (a + kHuge - 1) & ~uintptr_t{kHuge - 1}, hi = (a + bytes) & ~uintptr_t{kHuge - 1};
  // advice only: a kernel without THP (or a refusal) leaves 4 KiB pages
  if (hi > lo) (void)madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);
#else
  (void)p;
  (void)bytes;
#endif
}

void* huge_page_allocate(size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  if (bytes >= kHuge && huge_pages_wanted()) {
    // one huge page more than asked for, so an aligned run of whole pages
    // fits; the unaligned ends go back at once
    const size_t len = whole_pages(bytes);
    void* m = mmap(nullptr, len + kHuge, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (m == MAP_FAILED) throw std::bad_alloc();
    const uintptr_t a = reinterpret_cast<uintptr_t>(m), lo = (a + kHuge - 1) & ~uintptr_t{kHuge - 1};
    if (lo > a) munmap(m, lo - a);
    if (a + len + kHuge > lo + len) munmap(reinterpret_cast<void*>(lo + len), a + len + kHuge - (lo + len));
    // the whole pages the buffer fills (a part-filled last one stays in
    // 4 KiB pages, so the resident size is what is written)
    if (bytes / kHuge) (void)madvise(reinterpret_cast<void*>(lo), bytes / kHuge * kHuge, MADV_HUGEPAGE);
    return reinterpret_cast<void*>(lo);
  }
#endif
  return ::operator new(bytes);
}

void huge_page_free(void* p, size_t bytes) noexcept {
  if (!p) return;
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  if (bytes >= kHuge && huge_pages_wanted()) {
    munmap(p, whole_pages(bytes));
    return;
  }
#endif
  ::operator delete(p);
}

}  // namespace mvis
