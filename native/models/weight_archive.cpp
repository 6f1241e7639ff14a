#include "models/weight_archive.h"

#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <stdexcept>
#include <vector>

namespace moddm {
namespace {

[[noreturn]] void fail(const std::string& what) { throw std::runtime_error(what); }

// Little-endian unsigned field of `n` bytes at `at`, which must lie inside `bytes`.
uint64_t field(const std::string& bytes, uint64_t at, int n) {
  if (at > bytes.size() || bytes.size() - at < uint64_t(n)) fail("the zip directory points past the end of the file");
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(bytes[at + i]);
  return v;
}

// The opcodes of pickle protocols 0 to 5 by what follows them.
enum class Argument { none, fixed1, fixed2, fixed4, fixed8, length1, length4, length8, line, two_lines, unknown };

Argument argument_of(unsigned char op) {
  switch (op) {
    case '(': case '.': case '0': case '1': case '2': case 'N': case 0x88: case 0x89: case '}': case ']': case ')':
    case 't': case 0x85: case 0x86: case 0x87: case 'a': case 'e': case 's': case 'u': case 'd': case 'l': case 'R':
    case 'b': case 0x81: case 'Q': case 0x8f: case 0x90: case 0x91: case 0x92: case 0x93: case 0x94: case 'o':
    case 0x97: case 0x98:
      return Argument::none;
    case 'K': case 'q': case 'h': case 0x80: case 0x82:
      return Argument::fixed1;
    case 'M': case 0x83:
      return Argument::fixed2;
    case 'J': case 'r': case 'j': case 0x84:
      return Argument::fixed4;
    case 'G': case 0x95:
      return Argument::fixed8;
    case 'U': case 'C': case 0x8c: case 0x8a:
      return Argument::length1;
    case 'T': case 'B': case 'X': case 0x8b:
      return Argument::length4;
    case 0x8d: case 0x8e: case 0x96:
      return Argument::length8;
    case 'I': case 'L': case 'F': case 'S': case 'V': case 'p': case 'g': case 'P':
      return Argument::line;
    case 'c': case 'i':
      return Argument::two_lines;
    default:
      return Argument::unknown;
  }
}

bool ends_with(const std::string& text, const std::string& tail) {
  return text.size() >= tail.size() && text.compare(text.size() - tail.size(), tail.size(), tail) == 0;
}

// What a weight archive's storage reference says: tensor record `record` holds at least `bytes`.
struct StorageClaim {
  std::string record;
  uint64_t bytes;
};

// Bytes per element of the storage types a pickle names ("torch.HalfStorage"); 0 for any other.
uint64_t element_bytes(const std::string& storage_type) {
  static const std::map<std::string, uint64_t> sizes = {
      {"torch.FloatStorage", 4}, {"torch.HalfStorage", 2},  {"torch.BFloat16Storage", 2}, {"torch.DoubleStorage", 8},
      {"torch.LongStorage", 8},  {"torch.IntStorage", 4},   {"torch.ShortStorage", 2},    {"torch.CharStorage", 1},
      {"torch.ByteStorage", 1},  {"torch.BoolStorage", 1}};
  const auto it = sizes.find(storage_type);
  return it == sizes.end() ? 0 : it->second;
}

// A pickle's opcodes run against a model of LibTorch's unpickler stack, strict where LibTorch is not: it pops an
// empty stack or past a MARK, grows its memo table to whatever id it reads (gigabytes for one damaged LONG_BINPUT,
// found by fuzz_model_dir) and sizes a tensor's storage by the element count its reference claims, whatever the
// record behind it holds. The model keeps only strings, integers, globals and tuples, enough to read each storage
// reference ("storage", type, key, device, element count) into a claim on a record.
class PickleCheck {
 public:
  PickleCheck(const std::string& bytes, uint64_t begin, uint64_t size, const std::string& name)
      : bytes_(bytes), begin_(begin), end_(begin + size), name_(name) {
    const std::string data_pickle = "/data.pkl";
    if (ends_with(name, data_pickle)) records_ = name.substr(0, name.size() - data_pickle.size()) + "/data/";
  }

  void run(std::vector<StorageClaim>& claims) {
    uint64_t at = begin_;
    while (at < end_) {
      const unsigned char op = static_cast<unsigned char>(bytes_[at]);
      offset_ = at - begin_;
      const uint64_t argument = ++at;
      if (op == '.') return;  // STOP
      auto need = [&](uint64_t n) {
        if (end_ - at < n) fail("ends inside the opcode");
      };
      auto skip_line = [&] {
        const size_t newline = bytes_.find('\n', at);
        if (newline == std::string::npos || newline >= end_) fail("ends inside the opcode");
        at = newline + 1;
      };
      uint64_t length = 0;
      switch (argument_of(op)) {
        case Argument::none: break;
        case Argument::fixed1: need(1); at += 1; break;
        case Argument::fixed2: need(2); at += 2; break;
        case Argument::fixed4: need(4); at += 4; break;
        case Argument::fixed8: need(8); at += 8; break;
        case Argument::length1: need(1); length = field(bytes_, at, 1); at += 1; break;
        case Argument::length4: need(4); length = field(bytes_, at, 4); at += 4; break;
        case Argument::length8: need(8); length = field(bytes_, at, 8); at += 8; break;
        case Argument::line: skip_line(); break;
        case Argument::two_lines: skip_line(); skip_line(); break;
        case Argument::unknown: fail("holds an unknown opcode (" + std::to_string(op) + ")");
      }
      if (length > end_ - at)
        fail("claims " + std::to_string(length) + " bytes with " + std::to_string(end_ - at) + " left");
      at += length;
      step(op, argument, at, claims);
    }
    fail("ends before its STOP opcode");
  }

 private:
  // Values are shared, as LibTorch's are: a memo entry read back many times is not copied each time.
  struct Value;
  using Ref = std::shared_ptr<const Value>;
  struct Value {
    enum class Kind { other, text, integer, global, tuple } kind = Kind::other;
    std::string text;  // a string's, or a global's "module.name"
    int64_t integer = 0;
    std::vector<Ref> items;  // a tuple's
  };

  [[noreturn]] void fail(const std::string& what) const {
    moddm::fail("pickle " + name_ + " " + what + " at byte " + std::to_string(offset_));
  }

  std::vector<Ref>& top() { return frames_.back(); }
  Ref pop() {
    if (top().empty()) fail("pops a value that is not there (or past a MARK)");
    Ref v = std::move(top().back());
    top().pop_back();
    return v;
  }
  std::vector<Ref> pop_frame() {
    if (frames_.size() < 2) fail("ends a MARK that was never set");
    std::vector<Ref> items = std::move(frames_.back());
    frames_.pop_back();
    return items;
  }
  void push(Value v) { top().push_back(std::make_shared<const Value>(std::move(v))); }
  void push_other() { top().push_back(other_); }

  // The opcode `op`, whose argument lies in [argument, next), applied to the model.
  void step(unsigned char op, uint64_t argument, uint64_t next, std::vector<StorageClaim>& claims) {
    auto number = [&](int width) { return field(bytes_, argument, width); };
    switch (op) {
      case '(': frames_.emplace_back(); break;  // MARK
      case 'q': case 'r': {  // BINPUT, LONG_BINPUT
        const uint64_t id = number(op == 'q' ? 1 : 4);
        if (id > memo_.size())
          fail("stores memo entry " + std::to_string(id) + " after only " + std::to_string(memo_.size()));
        if (top().empty()) fail("stores an empty stack in the memo");
        if (id == memo_.size()) memo_.emplace_back();
        memo_[id] = top().back();
        break;
      }
      case 'h': case 'j': {  // BINGET, LONG_BINGET
        const uint64_t id = number(op == 'h' ? 1 : 4);
        if (id >= memo_.size()) fail("reads memo entry " + std::to_string(id) + ", which was never stored");
        top().push_back(memo_[id]);
        break;
      }
      case 'K': case 'M': push({Value::Kind::integer, {}, int64_t(number(op == 'K' ? 1 : 2)), {}}); break;
      case 'J': push({Value::Kind::integer, {}, int64_t(int32_t(uint32_t(number(4)))), {}}); break;
      case 0x8a: {  // LONG1: LibTorch reads only 8-byte ones
        const uint64_t width = number(1);
        push(width == 8 ? Value{Value::Kind::integer, {}, int64_t(field(bytes_, argument + 1, 8)), {}} : Value{});
        break;
      }
      case 'X': case 0x8c: {  // BINUNICODE, SHORT_BINUNICODE
        const uint64_t header = op == 'X' ? 4 : 1;
        push({Value::Kind::text, bytes_.substr(argument + header, next - argument - header), 0, {}});
        break;
      }
      case 'c': {  // GLOBAL "module\nname\n"
        std::string text = bytes_.substr(argument, next - argument - 1);
        std::replace(text.begin(), text.end(), '\n', '.');
        push({Value::Kind::global, text, 0, {}});
        break;
      }
      case 't': {  // TUPLE
        Value tuple{Value::Kind::tuple, {}, 0, pop_frame()};
        push(std::move(tuple));
        break;
      }
      case 0x85: case 0x86: case 0x87: {  // TUPLE1, TUPLE2, TUPLE3
        Value tuple{Value::Kind::tuple, {}, 0, {}};
        for (int i = 0; i <= op - 0x85; ++i) tuple.items.insert(tuple.items.begin(), pop());
        push(std::move(tuple));
        break;
      }
      case 'l': case 'd': {  // LIST, DICT
        if (pop_frame().size() % 2 != 0 && op == 'd') fail("builds a dict from an odd number of values");
        push_other();
        break;
      }
      case 'e': case 'u': {  // APPENDS, SETITEMS: onto the value below the MARK
        const size_t values = pop_frame().size();
        if (op == 'u' && values % 2 != 0) fail("sets items from an odd number of values");
        if (top().empty()) fail("appends to a value that is not there");
        break;
      }
      case 0x81: pop(); break;  // NEWOBJ: LibTorch drops its empty argument tuple
      case 'R': case 'b':       // REDUCE, BUILD: a global's index and its argument make one value
        pop();
        pop();
        push_other();
        break;
      case 'Q': claims.push_back(storage_claim(*pop())); push_other(); break;  // BINPERSID
      case 0x80: break;                                                       // PROTO
      default: push_other();  // a value, or an opcode LibTorch refuses
    }
  }

  StorageClaim storage_claim(const Value& reference) const {
    using Kind = Value::Kind;
    const auto& v = reference.items;
    if (reference.kind != Kind::tuple || v.size() != 5 || v[0]->kind != Kind::text || v[0]->text != "storage" ||
        v[1]->kind != Kind::global || v[2]->kind != Kind::text || v[3]->kind != Kind::text ||
        v[4]->kind != Kind::integer || v[4]->integer < 0)
      fail("holds a storage reference that is not (\"storage\", type, key, device, element count)");
    if (records_.empty()) fail("refers to a tensor record, which only data.pkl does");
    const uint64_t element = element_bytes(v[1]->text);
    if (element == 0) fail("names storage type " + v[1]->text + ", which no weight archive holds");
    uint64_t bytes = 0;
    if (__builtin_mul_overflow(uint64_t(v[4]->integer), element, &bytes))
      fail("claims a storage of " + std::to_string(v[4]->integer) + " elements");
    return {records_ + v[2]->text, bytes};
  }

  const std::string& bytes_;
  const uint64_t begin_, end_;
  const std::string& name_;
  std::string records_;  // where data.pkl's storage keys are records; empty for other pickles
  uint64_t offset_ = 0;
  const Ref other_ = std::make_shared<const Value>();
  std::vector<std::vector<Ref>> frames_ = std::vector<std::vector<Ref>>(1);  // the stack, split at each MARK
  std::vector<Ref> memo_;
};

// A record's bytes as written: stored ones as they are, deflated ones inflated to their stated size.
std::string record_bytes(const std::string& bytes, uint64_t data, uint64_t compressed, uint64_t size, uint64_t method,
                         const std::string& name) {
  if (method == 0) return bytes.substr(data, size);
  std::string out(size, '\0');
  z_stream z{};
  if (inflateInit2(&z, -MAX_WBITS) != Z_OK) fail("cannot inflate record " + name);
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data() + data));
  z.avail_in = static_cast<uInt>(std::min<uint64_t>(compressed, UINT32_MAX));
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(size);
  const int result = inflate(&z, Z_FINISH);
  const uint64_t written = z.total_out;
  inflateEnd(&z);
  if (result != Z_STREAM_END || written != size) fail("record " + name + " does not inflate to its stated size");
  return out;
}

// The TorchScript source LibTorch writes for an archive of named tensors, line by line: `class Module(Module):`,
// the `__parameters__`, `__buffers__` and `__annotations__` lists of quoted names, and attribute annotations. LibTorch compiles this
// source when it reads the archive, and its parser crashes on some damaged sources (found by fuzz_model_dir), so
// nothing else may reach it.
class SourceLine {
 public:
  explicit SourceLine(const std::string& line) : line_(line) {}
  bool literal(const char* text) {
    const size_t n = std::char_traits<char>::length(text);
    if (line_.compare(at_, n, text) != 0) return false;
    at_ += n;
    return true;
  }
  bool identifier() {
    const size_t start = at_;
    while (at_ < line_.size() && (std::isalnum(static_cast<unsigned char>(line_[at_])) || line_[at_] == '_')) ++at_;
    return at_ > start && !std::isdigit(static_cast<unsigned char>(line_[start]));
  }
  bool quoted_name() {  // a module path such as "layers.0.attention.weight"
    if (!literal("\"")) return false;
    const size_t start = at_;
    while (at_ < line_.size() && (std::isalnum(static_cast<unsigned char>(line_[at_])) || line_[at_] == '_' ||
                                  line_[at_] == '.'))
      ++at_;
    return at_ > start && literal("\"");
  }
  bool type() {
    for (const char* simple : {"Tensor", "int", "float", "bool", "str"}) {
      const size_t start = at_;
      if (literal(simple) && done()) return true;
      at_ = start;
    }
    if (!literal("__torch__")) return false;
    do {
      if (!literal(".") || !identifier()) return false;
    } while (!done());
    return true;
  }
  bool done() const { return at_ == line_.size(); }

 private:
  const std::string& line_;
  size_t at_ = 0;
};

bool is_source_line(const std::string& line) {
  if (line.empty()) return true;
  SourceLine l(line);
  if (l.literal("class ")) return l.identifier() && l.literal("(Module):") && l.done();
  if (!l.literal("  ")) return false;
  if (l.literal("__parameters__ = [") || l.literal("__buffers__ = [") || l.literal("__annotations__ = [")) {
    while (!l.literal("]"))
      if (!l.quoted_name() || !l.literal(", ")) return false;
    return l.done();
  }
  if (l.literal("__annotations__[")) return l.quoted_name() && l.literal("] = ") && l.type();
  return l.identifier() && l.literal(" : ") && l.type();
}

bool is_source(const std::string& name) {
  return name.find("/code/") != std::string::npos && ends_with(name, ".py");
}

bool is_pickle(const std::string& name) {
  return ends_with(name, ".pkl") || ends_with(name, "_pkl");
}

}  // namespace

void check_archive_source(const std::string& source, const std::string& name) {
  size_t begin = 0, number = 1;
  while (begin <= source.size()) {
    const size_t end = std::min(source.find('\n', begin), source.size());
    if (!is_source_line(source.substr(begin, end - begin)))
      fail("TorchScript source " + name + " line " + std::to_string(number) +
           " is not what a weight archive holds (a damaged file)");
    begin = end + 1;
    ++number;
  }
}

void check_weight_archive(const std::string& bytes, int64_t max_record_bytes) {
  constexpr uint64_t kEndRecord = 22, kLargestComment = 65535;
  // The source lists every tensor's name once or twice: a few hundred bytes per tensor.
  constexpr uint64_t kLargestSource = uint64_t(16) << 20;
  const uint64_t n = bytes.size();
  if (n < kEndRecord) fail("too short to be a zip archive");
  uint64_t end_record = std::string::npos;
  for (uint64_t at = n - kEndRecord + 1; at-- > (n > kEndRecord + kLargestComment ? n - kEndRecord - kLargestComment : 0);)
    if (field(bytes, at, 4) == 0x06054b50) {
      end_record = at;
      break;
    }
  if (end_record == std::string::npos) fail("no zip directory at the end of the file");
  uint64_t entries = field(bytes, end_record + 10, 2);
  uint64_t directory = field(bytes, end_record + 16, 4);
  if (entries == 0xffff || directory == 0xffffffff) {
    // Zip64: the locator just before the end record points at the 64-bit end record.
    if (end_record < 20 || field(bytes, end_record - 20, 4) != 0x07064b50) fail("a zip64 directory without its locator");
    const uint64_t zip64_end = field(bytes, end_record - 20 + 8, 8);
    if (field(bytes, zip64_end, 4) != 0x06064b50) fail("the zip64 locator points at no zip64 directory");
    entries = field(bytes, zip64_end + 32, 8);
    directory = field(bytes, zip64_end + 48, 8);
  }
  const uint64_t limit = static_cast<uint64_t>(max_record_bytes);
  std::map<std::string, uint64_t> record_sizes;
  std::vector<StorageClaim> claims;
  uint64_t at = directory;
  for (uint64_t e = 0; e < entries; ++e) {
    if (field(bytes, at, 4) != 0x02014b50) fail("a damaged zip directory entry");
    const uint64_t method = field(bytes, at + 10, 2);
    uint64_t compressed = field(bytes, at + 20, 4), size = field(bytes, at + 24, 4);
    const uint64_t name_length = field(bytes, at + 28, 2), extra_length = field(bytes, at + 30, 2),
                   comment_length = field(bytes, at + 32, 2);
    uint64_t local = field(bytes, at + 42, 4);
    if (at + 46 + name_length + extra_length + comment_length > n) fail("a zip directory entry runs past the file's end");
    const std::string name = bytes.substr(at + 46, name_length);
    // Zip64 sizes and offset follow in an extra field (id 1), in this order, for each field marked 0xffffffff.
    for (uint64_t x = at + 46 + name_length; x + 4 <= at + 46 + name_length + extra_length;) {
      const uint64_t id = field(bytes, x, 2), length = field(bytes, x + 2, 2);
      uint64_t value = x + 4;
      if (id == 1) {
        for (uint64_t* v : {&size, &compressed, &local})
          if (*v == 0xffffffff) {
            if (value + 8 > x + 4 + length) fail("record " + name + " has a damaged zip64 field");
            *v = field(bytes, value, 8);
            value += 8;
          }
      }
      x += 4 + length;
    }
    // LibTorch finds records by name: with two of one name, the one checked need not be the one it reads.
    if (!record_sizes.emplace(name, size).second) fail("the zip directory lists record " + name + " twice");
    if (method != 0 && method != 8)
      fail("record " + name + " uses zip compression method " + std::to_string(method) + " (only stored and deflate)");
    if (size > limit)
      fail("record " + name + " claims " + std::to_string(size) + " bytes, more than a model's weights may hold (" +
           std::to_string(limit) + ")");
    if (method == 0 && compressed != size) fail("stored record " + name + " has two different sizes");
    if (field(bytes, local, 4) != 0x04034b50) fail("record " + name + " has no local zip header");
    const uint64_t data = local + 30 + field(bytes, local + 26, 2) + field(bytes, local + 28, 2);
    if (data > n || compressed > n - data)
      fail("record " + name + " runs past the end of the file (truncated)");
    if (is_pickle(name)) {
      if (method != 0) fail("pickle " + name + " is compressed; weight archives store their pickles as they are");
      PickleCheck(bytes, data, size, name).run(claims);
    }
    if (is_source(name)) {
      if (size > kLargestSource)
        fail("TorchScript source " + name + " claims " + std::to_string(size) + " bytes, more than a weight archive's");
      check_archive_source(record_bytes(bytes, data, compressed, size, method, name), name);
    }
    at += 46 + name_length + extra_length + comment_length;
  }
  for (const StorageClaim& claim : claims) {
    const auto record = record_sizes.find(claim.record);
    if (record == record_sizes.end()) fail("a tensor's storage is record " + claim.record + ", which the archive lacks");
    if (record->second < claim.bytes)
      fail("a tensor's storage claims " + std::to_string(claim.bytes) + " bytes of record " + claim.record +
           ", which holds " + std::to_string(record->second));
  }
}

std::string read_checked_weight_archive(const std::string& path, int64_t max_record_bytes) {
  std::error_code error;
  const auto size = std::filesystem::file_size(path, error);
  if (error) fail("cannot read its size (" + error.message() + ")");
  // The zip's own records (names, headers, the TorchScript code) are a small share of the file.
  if (size > uint64_t(max_record_bytes) + (uint64_t(64) << 20))
    fail(std::to_string(size) + " bytes, more than a model's weights may hold");
  // Sized up front: a string grown by appending would hold up to twice the file while it is read.
  std::ifstream in(path, std::ios::binary);
  std::string bytes(size, '\0');
  if (!in.read(bytes.data(), static_cast<std::streamsize>(size)) || in.peek() != std::char_traits<char>::eof())
    fail("cannot read it");
  check_weight_archive(bytes, max_record_bytes);
  return bytes;
}

}  // namespace moddm
