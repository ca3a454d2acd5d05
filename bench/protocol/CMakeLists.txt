# Decoding speed per format (MB/s). Run: build/bench/protocol/protocol_bench
add_executable(protocol_bench protocol_bench.cpp)
target_link_libraries(protocol_bench PRIVATE magcal_protocol magcal_sim benchmark::benchmark magcal_warnings)
