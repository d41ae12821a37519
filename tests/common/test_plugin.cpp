// A plugin for plugin_test: its table's ABI is whatever the test is built to expect.
#include "rar/plugin.hpp"

namespace {
struct TestTable {
  rar::plugin::PluginHeader header;
  int (*answer)();
};
const TestTable kTable{{7, sizeof(TestTable)}, [] { return 42; }};
}  // namespace

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_test_plugin() {
  return &kTable.header;
}
