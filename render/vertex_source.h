/// @file vertex_source.h
/// @brief Per-atom data the renderers draw, a brick at a time through an
/// LRU cache under a byte budget: positions, ids, species, the value the
/// colouring needs (the defect formula's RGBA, or one channel for a colour
/// map) and, when the store has a mesh, the surface vertex normals.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "io/box.h"
#include "io/defects.h"
#include "render/scene.h"
#include "stream/lru_cache.h"

namespace mvis {

class Store;
class MeshReader;

/// What each atom carries for the colouring: an RGBA colour (the defect
/// formula; its opacity converted to extinction) or one scalar (a channel
/// for the colour map).
struct Channel {
  enum Kind { DefectFormula, DefectColumn, StoreScalar, Species, StructureColumn } kind = DefectFormula;
  DefectChannel defect = DefectChannel::Scalar;  ///< DefectColumn: which
  int column = 0;                                ///< StoreScalar: its index
  std::string name;  ///< StructureColumn: cna, acna or csp
  /// cna and acna: type codes, coloured by category (OVITO's colours)
  bool categorical() const;
};

/// The channel `color_by` names ("defects", "species", a defect channel, a
/// structure channel (cna, acna, csp) or a store scalar; "auto" is "defects" when the store has defect values,
/// else "species"). `key` names the scene key in errors.
/// @throws InputError (unknown channel; defects asked for but none: says
/// which prep to run).
Channel resolve_channel(const Store& store, const std::string& color_by, bool have_defects,
                        const std::string& key = "volume.color_by");

/// The data of one brick's atoms (store rows [first, first + n)).
struct BrickVerts {
  uint64_t first = 0;
  std::vector<Vec3> pos;
  std::vector<int64_t> id;
  std::vector<int32_t> species;
  std::vector<Rgba> value;                   ///< RGBA (defect formula) or [0] = scalar
  std::vector<float> defect_scalar;          ///< when asked for
  std::vector<std::array<float, 3>> normal;  ///< when there is a mesh
  static uint64_t bytes(const BrickVerts& v) { return v.pos.size() * (24 + 8 + 4 + 16 + 4 + 12) + 64; }
};

class VertexSource {
 public:
  /// `mesh` may be null (no normals). `defect_scalar`: also load the
  /// combined defect scalar of every atom.
  VertexSource(const Store& store, const MeshReader* mesh, const Scene& scene, const Channel& ch, uint64_t budget,
               bool defect_scalar = false);

  std::shared_ptr<const BrickVerts> get(size_t brick);
  size_t brick_of(uint64_t row) const;
  uint64_t peak_bytes() const { return cache_.peak_bytes(); }
  const Store& store() const { return store_; }
  std::shared_ptr<const BrickVerts> load(size_t brick) const;

 private:
  const Store& store_;
  const MeshReader* mesh_;
  const Scene& scene_;
  Channel ch_;
  bool defect_scalar_;
  LruCache<size_t, BrickVerts> cache_;
  std::vector<uint64_t> offsets_;
};

class ColorMap;

/// The colour map of a colour-by-channel render: the scene's user entries,
/// or its preset over the scene's range, or else over the channel's min
/// and max across the store (one pass over `verts`).
/// A categorical channel (cna, acna) without user entries gets one colour
/// per structure type, constant over each code +- 0.5; so does "species"
/// (each species' own colour, as in the atom-ball mode) unless the scene
/// asks for a colour map (entries, a range or another preset).
/// `range`: the channel's min and max when the caller has them already
/// (channel_value_range over every brick, e.g. a share per MPI rank).
ColorMap channel_colormap(const Scene& scene, VertexSource& verts, size_t bricks, const Channel& ch = {},
                          const std::pair<double, double>* range = nullptr);
/// Whether channel_colormap takes its range from the values (a pass over
/// every brick) rather than from the scene or the channel.
bool colormap_scans_values(const Scene& scene, const VertexSource& verts, const Channel& ch);
/// The min and max of the channel's values over bricks [b0, b1) ({+inf,
/// -inf} when they hold none): min and max, so the range of several shares
/// joined is the range of the whole, whatever the split.
std::pair<double, double> channel_value_range(VertexSource& verts, size_t b0, size_t b1);

/// Whether "species" is drawn in the species' own colours (see channel_colormap).
bool species_colours(const Scene& scene, const Channel& ch);

struct LegendSpec;
/// The legend of a colour-by-channel render: swatches naming the structure
/// types of a categorical channel or the elements of species colours
/// (those the store has), else the map's bar.
LegendSpec channel_legend(const Store& store, const Scene& scene, const Channel& ch, const ColorMap& map);
/// Swatches naming the species the store has (up to 16), in their colours.
LegendSpec species_legend(const Store& store);

}  // namespace mvis
