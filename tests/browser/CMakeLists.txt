# The viewer site (rar-eval view) in a real headless Chromium, driven over WebDriver by
# drive.py (Python stdlib only); run_browser_test.sh makes the results, the site, and runs it.
add_executable(browser-make-results make_results.cpp)
target_include_directories(browser-make-results PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(browser-make-results PRIVATE fake_vlm rar_dataset GTest::gtest)
target_compile_definitions(browser-make-results PRIVATE RAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                        RAR_EVAL_BIN="$<TARGET_FILE:rar-eval>")
add_dependencies(browser-make-results rar-main)

add_test(NAME browser.viewer_site
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_browser_test.sh $<TARGET_FILE:rar-eval>
                 $<TARGET_FILE:browser-make-results> ${CMAKE_CURRENT_SOURCE_DIR}/drive.py)
# 77: chromium or chromedriver missing outside CI (in CI the script fails instead).
set_tests_properties(browser.viewer_site PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
