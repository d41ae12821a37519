find_package(OpenSSL REQUIRED)
rar_stage(common SOURCES util.cpp DEPS OpenSSL::Crypto Threads::Threads)
