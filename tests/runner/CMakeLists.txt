find_package(SQLite3 REQUIRED)  # tests/sqlite_fault.hpp injects cache write failures
rar_test(runner_test SOURCES runner_test.cpp
         DEPS rar_runner rar_assets rar_dataset fake_vlm SQLite::SQLite3 fmt::fmt)
# The commands' plugins (librar_http, _plot, _faiss, _clip_torch) missing: runs the CLI.
rar_test(runner_plugins_test SOURCES plugins_missing_test.cpp DEPS rar_dataset fake_vlm)
# The typed results record: one verdict per file in every command, versions, per-config
# fingerprints.
rar_test(results_record_test SOURCES results_record_test.cpp DEPS rar_runner rar_dataset fake_vlm)
# The run settings table: its four forms, bad values and broken templates (runs the CLI).
rar_test(run_settings_test SOURCES run_settings_test.cpp DEPS rar_runner rar_dataset fake_vlm)
# run --task tree end to end against the fake server, with and without the schema; score
# and report of its results; sim --results, view and the gate of a tree run.
rar_test(tree_run_test SOURCES tree_run_test.cpp DEPS rar_runner rar_tree rar_sim rar_dataset fake_vlm)
