find_package(assimp REQUIRED)
rar_stage(mesh SOURCES mesh.cpp DEPS assimp::assimp)
