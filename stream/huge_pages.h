/// @file huge_pages.h
/// @brief Transparent huge pages for large buffers that are filled right
/// after they are allocated (a brick's atoms, a neighbour grid). The first
/// touch of a fresh 4 KiB page costs a fault and a zero-fill; on the
/// development VM it was a fifth of the structure stage's CPU (about 10 µs
/// a page; a 2 MiB page costs one fault for 512 of them). Only whole 2 MiB
/// pages inside a buffer are advised, so a buffer that is filled whole
/// keeps the resident size it had. `MVIS_NO_HUGE_PAGES=1` turns the advice
/// off (for comparisons). Where the kernel has transparent huge pages off
/// (or `never`), the advice does nothing.
#pragma once

#include <cstddef>
#include <new>
#include <vector>

namespace mvis {

/// madvise(MADV_HUGEPAGE) on the 2 MiB-aligned pages inside [p, p + bytes);
/// nothing when there is none, or with MVIS_NO_HUGE_PAGES=1. Call it
/// before the buffer is first written.
void advise_huge_pages(const void* p, size_t bytes);

/// Memory for HugePageAllocator: a buffer of 2 MiB or more is a mapping of
/// its own (mmap), 2 MiB aligned, its whole 2 MiB pages advised for huge
/// pages; a smaller one comes from operator new.
void* huge_page_allocate(size_t bytes);
void huge_page_free(void* p, size_t bytes) noexcept;

/// A std::allocator for the large per-thread scratch arrays of the
/// neighbour passes (kept from brick to brick, so the mmap of a new buffer
/// is rare): every page of them but a part-filled last one is a huge page.
template <class T>
struct HugePageAllocator {
  using value_type = T;
  HugePageAllocator() = default;
  template <class U>
  HugePageAllocator(const HugePageAllocator<U>&) noexcept {}
  T* allocate(size_t n) {
    if (n > static_cast<size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
    return static_cast<T*>(huge_page_allocate(n * sizeof(T)));
  }
  void deallocate(T* p, size_t n) noexcept { huge_page_free(p, n * sizeof(T)); }
  template <class U>
  bool operator==(const HugePageAllocator<U>&) const noexcept {
    return true;
  }
};

/// Makes room for n elements in v, which is empty or whose contents the
/// caller is about to overwrite whole: a new buffer (the old contents are
/// dropped, not copied) advised for huge pages before anything touches it.
/// Nothing when v holds room for n already; else room for n, and with
/// `spare` an eighth more, so a slightly larger next brick finds it. Only
/// the whole pages of the first n elements are advised: a buffer filled to
/// n keeps the resident size it would have had.
template <class T, class A>
void reserve_fresh(std::vector<T, A>& v, size_t n, bool spare = true) {
  if (v.capacity() >= n) return;
  std::vector<T, A>().swap(v);
  v.reserve(spare ? n + n / 8 : n);
  advise_huge_pages(v.data(), n * sizeof(T));
}

}  // namespace mvis
