/// @file mpi_world.h
/// @brief The MPI side of stream/comm.h, for main only: under mpirun (or
/// srun) the world becomes MPI_COMM_WORLD; started plainly, mvis never calls
/// MPI_Init and is the single process it always was.
#pragma once

#include <string>

namespace mvis {

/// MPI_Init and set_world when the environment says a launcher started this
/// process (Open MPI's OMPI_COMM_WORLD_SIZE, PMIx or PMI variables) and
/// MVIS_MPI is not 0. Ranks other than 0 send stdout to /dev/null, so the
/// job prints one report. @throws IoError when MPI_Init fails.
void start_mpi_world(int& argc, char**& argv);
/// MPI_Finalize (when started), back to a single process.
void end_mpi_world();
/// For `mvis --version`: the MPI library mvis is built with, or that it is
/// built without.
std::string mpi_version();

}  // namespace mvis
