# tree: the assembly-tree task (issue 24): the tree type, its metrics and table, the floors,
# published tree directories, the tree answer parser, and interchangeable parts derived from
# the meshes. rar_parse is public: tree.hpp uses its ParseStrategy.
rar_stage(tree SOURCES tree.cpp tree_metrics.cpp classes.cpp tables.cpp floors.cpp answer.cpp
                       equivalence.cpp tree_report.cpp run_trees.cpp
          PUBLIC rar_dataset rar_report rar_parse nlohmann_json::nlohmann_json
          PRIVATE rar_common rar_mesh rar_predictors fmt::fmt spdlog::spdlog)
