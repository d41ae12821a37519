# tools/slurm on a real Slurm cluster of one node started by the test (slurm-cluster.sh:
# munged, slurmctld and slurmd as root, every file in the test's temp dir): a 4-task array of
# the offline predictors plus its merge job, a VLM run against the fake server as a 3-task
# array with one task cancelled mid-run and requeued, and the merge of an incomplete array.
# slurm_test.sh drives it; the data is the fixture dataset (slurm-fixture-data).
add_executable(slurm-fixture-data write_fixture.cpp)
target_include_directories(slurm-fixture-data PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(slurm-fixture-data PRIVATE rar_dataset GTest::gtest)
target_compile_definitions(slurm-fixture-data PRIVATE RAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                      RAR_EVAL_BIN="$<TARGET_FILE:rar-eval>")
add_dependencies(slurm-fixture-data rar-main fake-vlm-server)

add_test(NAME slurm.arrays
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm_test.sh $<TARGET_FILE:rar-eval>
                 $<TARGET_FILE:slurm-fixture-data> $<TARGET_FILE:fake-vlm-server>
                 ${PROJECT_SOURCE_DIR})
# 77: not root, or the Slurm/munge packages missing, outside CI (in CI the script fails).
set_tests_properties(slurm.arrays PROPERTIES LABELS slurm TIMEOUT 600 SKIP_RETURN_CODE 77)
