find_package(OpenSSL REQUIRED)
rar_stage(common SOURCES util.cpp template.cpp PRIVATE OpenSSL::Crypto Threads::Threads)
# The last place default_prompts_dir() looks: the source tree this binary was built from.
target_compile_definitions(rar_common PRIVATE RAR_SOURCE_PROMPTS_DIR="${PROJECT_SOURCE_DIR}/prompts")
