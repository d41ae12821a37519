# The viewer: page models, escaping and a site built in-process on the fixture dataset
# (view_test); rar-eval view on fixture results with every link checked (view_cli_test).
rar_test(view_test NO_CLI SOURCES view_test.cpp
         DEPS rar_view rar_runner rar_assets rar_image rar_common rar_dataset nlohmann_json::nlohmann_json
              spdlog::spdlog)
rar_test(view_cli_test SOURCES view_cli_test.cpp
         DEPS rar_dataset rar_image rar_common fake_vlm nlohmann_json::nlohmann_json)
