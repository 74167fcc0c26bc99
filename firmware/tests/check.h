// A tiny test framework for the native C++ tests (no network, so no gtest): CHECK and TEST.
#pragma once
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace check {
struct Test {
  const char* name;
  void (*fn)();
  Test* next;
};
inline Test*& head() {
  static Test* h = nullptr;
  return h;
}
inline int& failures() {
  static int f = 0;
  return f;
}
struct Register {
  Register(Test* t) {
    t->next = head();
    head() = t;
  }
};
// Runs every test (or those whose name contains argv[1]); returns the process exit code.
inline int run_all(int argc, char** argv) {
  Test* list[256];
  int n = 0;
  for (Test* t = head(); t && n < 256; t = t->next) list[n++] = t;
  int ran = 0;
  for (int i = n - 1; i >= 0; --i) {  // registration order
    if (argc > 1 && !std::strstr(list[i]->name, argv[1])) continue;
    const int before = failures();
    list[i]->fn();
    ++ran;
    std::printf("%s %s\n", failures() == before ? "PASS" : "FAIL", list[i]->name);
  }
  std::printf("%d tests, %d failed checks\n", ran, failures());
  return failures() == 0 && ran > 0 ? 0 : 1;
}
}  // namespace check

#define CHECK(cond)                                                               \
  do {                                                                            \
    if (!(cond)) {                                                                \
      std::printf("  %s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);      \
      ++check::failures();                                                        \
    }                                                                             \
  } while (0)
#define CHECK_EQ(a, b)                                                                             \
  do {                                                                                             \
    const long long va_ = (long long)(a), vb_ = (long long)(b);                                    \
    if (va_ != vb_) {                                                                              \
      std::printf("  %s:%d: CHECK_EQ failed: %s == %s (%lld vs %lld)\n", __FILE__, __LINE__, #a, #b, \
                  va_, vb_);                                                                       \
      ++check::failures();                                                                         \
    }                                                                                              \
  } while (0)
#define TEST(name)                                           \
  static void name();                                        \
  static check::Test test_##name = {#name, name, nullptr};   \
  static check::Register reg_##name(&test_##name);           \
  static void name()
