# ctest fixture for test_lerobot_export: two scripted episodes with six 96x128 cameras, and their
# LeRobot export (H.264), and the same seeds recorded live as a LeRobot dataset, made once for
# every test of the suite. DIR/ready marks it whole.
file(REMOVE_RECURSE ${DIR})
execute_process(COMMAND ${AVALOHA} collect --task peg_insertion --episodes 2 --cameras 96x128
                        --out ${DIR}/hdf5 RESULT_VARIABLE rc OUTPUT_QUIET ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "collect failed (${rc}): ${err}")
endif()
execute_process(COMMAND ${AVALOHA} dataset export --format lerobot --codec h264 --from ${DIR}/hdf5
                        --out ${DIR}/lerobot --task "insert the peg"
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
file(WRITE ${DIR}/export.log "${err}${out}")
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "export failed (${rc}): ${err}${out}")
endif()
# The same two seeds recorded straight into a LeRobot dataset while they run.
execute_process(COMMAND ${AVALOHA} collect --task peg_insertion --episodes 2 --cameras 96x128
                        --format lerobot --task-text "insert the peg" --out ${DIR}/live
                RESULT_VARIABLE rc OUTPUT_QUIET ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "collect --format lerobot failed (${rc}): ${err}")
endif()
file(WRITE ${DIR}/ready "")
