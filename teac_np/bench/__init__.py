"""The speed benchmark: phases, the matmul floor, and the SB3/SBX peers."""
