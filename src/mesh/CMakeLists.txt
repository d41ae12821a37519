find_package(assimp REQUIRED)
rar_stage(mesh SOURCES mesh.cpp PRIVATE assimp::assimp)
