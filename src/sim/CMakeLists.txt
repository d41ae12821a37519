find_package(PkgConfig REQUIRED)
pkg_check_modules(BULLET REQUIRED IMPORTED_TARGET bullet)
rar_stage(sim SOURCES world.cpp controller.cpp episode.cpp log.cpp
          DEPS rar_common rar_dataset rar_metrics PkgConfig::BULLET nlohmann_json::nlohmann_json fmt::fmt)
