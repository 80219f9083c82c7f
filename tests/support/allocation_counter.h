// Counts heap allocations so that a test can show a steady-state loop makes none (the Drake
// habit). It replaces the whole global operator new/delete family (nothrow and array forms too,
// so no allocation bypasses the counter and every delete matches its new; Catch2 itself uses
// new(std::nothrow)). Include it in exactly ONE source file of a test executable: replacement
// allocation functions must be defined once per program and cannot be inline.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace needlepick::testing {

inline std::atomic<std::size_t> g_allocation_count{0};
inline thread_local std::size_t t_allocation_count = 0;

/// Heap allocations made by the program so far (any thread).
inline std::size_t allocation_count() { return g_allocation_count.load(); }
/// Heap allocations made by the calling thread so far.
inline std::size_t thread_allocation_count() { return t_allocation_count; }

}  // namespace needlepick::testing

// GCC pairs the inlined malloc/free below with new/delete expressions in the same unit and
// warns; the pairing is right by construction (every replacement new mallocs).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif
void* operator new(std::size_t size) {
  needlepick::testing::g_allocation_count.fetch_add(1, std::memory_order_relaxed);
  ++needlepick::testing::t_allocation_count;
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return ::operator new(size); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  needlepick::testing::g_allocation_count.fetch_add(1, std::memory_order_relaxed);
  ++needlepick::testing::t_allocation_count;
  return std::malloc(size == 0 ? 1 : size);
}
void* operator new[](std::size_t size, const std::nothrow_t& tag) noexcept {
  return ::operator new(size, tag);
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
