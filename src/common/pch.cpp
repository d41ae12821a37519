// The one source of rar_pch (CMakeLists.txt): the target exists to build the precompiled
// header that every stage reuses, and CMake needs a file to compile for it.
