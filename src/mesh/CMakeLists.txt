# mesh: TriangleMesh and its arithmetic; load_mesh forwards to the plugin librar_mesh_io.so
# (assimp), so that a binary linking this stage never maps assimp until it reads a mesh.
rar_stage(mesh SOURCES mesh.cpp PRIVATE rar_common)
find_package(assimp REQUIRED)
rar_plugin(mesh_io SOURCES assimp_mesh.cpp PRIVATE assimp::assimp)
