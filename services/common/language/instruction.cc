#include "services/common/language/instruction.h"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <map>
#include <set>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace clasp::language {
namespace {

// A token after normalisation; `plural` remembers a stripped plural ending.
struct Token {
  std::string word;
  bool plural = false;
};

// Multi-word phrases folded into one canonical token before anything else. Longest first
// within the table is not required: the matcher tries every phrase at every position and
// prefers the longest match.
const std::vector<std::pair<std::vector<std::string>, std::string>>& Phrases() {
  static const auto* kPhrases = new std::vector<std::pair<std::vector<std::string>, std::string>>{
      // relations
      {{"to", "the", "left", "of"}, "@leftof"},
      {{"on", "the", "left", "of"}, "@leftof"},
      {{"on", "the", "left", "side", "of"}, "@leftof"},
      {{"left", "of"}, "@leftof"},
      {{"to", "the", "right", "of"}, "@rightof"},
      {{"on", "the", "right", "of"}, "@rightof"},
      {{"on", "the", "right", "side", "of"}, "@rightof"},
      {{"right", "of"}, "@rightof"},
      {{"in", "front", "of"}, "@infrontof"},
      {{"front", "of"}, "@infrontof"},
      {{"in", "back", "of"}, "@behind"},
      {{"at", "the", "back", "of"}, "@behind"},
      {{"behind"}, "@behind"},
      {{"beyond"}, "@behind"},
      {{"next", "to"}, "@near"},
      {{"close", "to"}, "@near"},
      {{"closest", "to"}, "@near"},
      {{"nearest", "to"}, "@near"},
      {{"nearest"}, "nearest"},
      {{"near", "to"}, "@near"},
      {{"near"}, "@near"},
      {{"beside"}, "@near"},
      {{"besides"}, "@near"},
      {{"by", "the"}, "@near"},
      {{"farthest", "from"}, "@far"},
      {{"furthest", "from"}, "@far"},
      {{"far", "from"}, "@far"},
      {{"away", "from"}, "@far"},
      // verbs that mean "all objects"
      {{"clean", "up"}, "sort"},
      {{"tidy", "up"}, "sort"},
      {{"clear", "up"}, "sort"},
      {{"put", "away"}, "sort"},
      {{"pick", "up"}, "pick"},
      {{"every", "object"}, "everything"},
      {{"every", "single", "object"}, "everything"},
      {{"all", "objects"}, "everything"},
      {{"all", "the", "objects"}, "everything"},
      {{"all", "items"}, "everything"},
      {{"all", "the", "items"}, "everything"},
      {{"all", "things"}, "everything"},
      {{"all", "the", "things"}, "everything"},
      {{"one", "of"}, "@oneof"},
      // object synonyms
      {{"rubber", "duck"}, "duck"},
      {{"rubber", "ducky"}, "duck"},
      {{"rubber", "duckie"}, "duck"},
      {{"toy", "duck"}, "duck"},
      {{"teddy", "bear"}, "teddy"},
      {{"stuffed", "animal"}, "teddy"},
      {{"stuffed", "bear"}, "teddy"},
      {{"toy", "bear"}, "teddy"},
      {{"lego", "brick"}, "lego"},
      {{"lego", "block"}, "lego"},
      {{"lego", "piece"}, "lego"},
      {{"building", "brick"}, "lego"},
      {{"block", "of", "wood"}, "cuboid"},
      {{"piece", "of", "wood"}, "cuboid"},
      {{"wooden", "block"}, "cuboid"},
      {{"wood", "block"}, "cuboid"},
      {{"rectangular", "block"}, "cuboid"},
      {{"square", "block"}, "cuboid"},
      {{"rectangular", "prism"}, "cuboid"},
      {{"cylindrical", "block"}, "cylinder"},
      {{"round", "block"}, "cylinder"},
      {{"semi", "cylinder"}, "semi_cylinder"},
      {{"half", "cylinder"}, "semi_cylinder"},
      {{"semi", "cylindrical", "block"}, "semi_cylinder"},
      {{"half", "cylindrical", "block"}, "semi_cylinder"},
      {{"half", "round", "block"}, "semi_cylinder"},
      {{"half", "moon"}, "semi_cylinder"},
      {{"triangular", "prism"}, "triangular"},
      {{"triangular", "block"}, "triangular"},
      {{"triangle", "block"}, "triangular"},
      {{"triangle", "prism"}, "triangular"},
      {{"screw", "driver"}, "screwdriver"},
      {{"pair", "of", "scissors"}, "scissors"},
      {{"pair", "of", "pliers"}, "pliers"},
      {{"toy", "hammer"}, "hammer"},
      {{"tool", "box"}, "tools zone"},
      {{"toy", "box"}, "toys zone"},
  };
  return *kPhrases;
}

// Single-word synonyms onto canonical words.
const std::map<std::string, std::string>& WordSynonyms() {
  static const auto* kMap = new std::map<std::string, std::string>{
      {"bananna", "banana"},
      {"plantain", "banana"},
      {"duckie", "duck"},
      {"ducky", "duck"},
      {"duckling", "duck"},
      {"legos", "lego"},
      {"duplo", "lego"},
      {"bear", "teddy"},
      {"teddybear", "teddy"},
      {"plush", "teddy"},
      {"plushie", "teddy"},
      {"plushy", "teddy"},
      {"teddie", "teddy"},
      {"cube", "cuboid"},
      {"box", "cuboid"},
      {"brick", "cuboid"},
      {"plank", "cuboid"},
      {"tube", "cylinder"},
      {"column", "cylinder"},
      {"cylindrical", "cylinder"},
      {"semicylinder", "semi_cylinder"},
      {"halfcylinder", "semi_cylinder"},
      {"arch", "semi_cylinder"},
      {"sphere", "ball"},
      {"orb", "ball"},
      {"globe", "ball"},
      {"wedge", "triangular"},
      {"triangle", "triangular"},
      {"prism", "triangular"},
      {"ramp", "triangular"},
      {"mallet", "hammer"},
      {"shears", "scissors"},
      {"scissor", "scissors"},
      {"driver", "screwdriver"},
      {"turner", "spatula"},
      {"flipper", "spatula"},
      {"spatular", "spatula"},
      {"plier", "pliers"},
      {"pincers", "pliers"},
      {"pincer", "pliers"},
      {"violet", "purple"},
      {"gray", "grey"},
      {"silver", "grey"},
      {"gold", "yellow"},
      {"golden", "yellow"},
      {"wooden", "brown"},
      {"utensil", "tool"},
      {"toolbox", "tools zone"},
      {"toybox", "toys zone"},
      {"centre", "middle"},
      {"center", "middle"},
      {"central", "middle"},
      {"organize", "sort"},
      {"organise", "sort"},
      {"tidy", "sort"},
      {"clear", "sort"},
      {"arrange", "sort"},
      {"declutter", "sort"},
  };
  return *kMap;
}

const std::map<std::string, ColourName>& ColourWords() {
  static const auto* kMap = new std::map<std::string, ColourName>{
      {"red", ColourName::kRed},       {"orange", ColourName::kOrange},
      {"yellow", ColourName::kYellow}, {"green", ColourName::kGreen},
      {"blue", ColourName::kBlue},     {"purple", ColourName::kPurple},
      {"pink", ColourName::kPink},     {"brown", ColourName::kBrown},
      {"black", ColourName::kBlack},   {"white", ColourName::kWhite},
      {"grey", ColourName::kGrey},
  };
  return *kMap;
}

const std::map<std::string, SizeAttribute>& SizeWords() {
  static const auto* kMap = new std::map<std::string, SizeAttribute>{
      {"big", SizeAttribute::kLarge},   {"large", SizeAttribute::kLarge},
      {"huge", SizeAttribute::kLarge},  {"giant", SizeAttribute::kLarge},
      {"small", SizeAttribute::kSmall}, {"little", SizeAttribute::kSmall},
      {"tiny", SizeAttribute::kSmall},  {"mini", SizeAttribute::kSmall},
      {"long", SizeAttribute::kLong},   {"short", SizeAttribute::kShort},
      {"tall", SizeAttribute::kTall},   {"high", SizeAttribute::kTall},
      {"flat", SizeAttribute::kFlat},   {"thin", SizeAttribute::kFlat},
  };
  return *kMap;
}

const std::map<std::string, Superlative>& SuperlativeWords() {
  static const auto* kMap = new std::map<std::string, Superlative>{
      {"biggest", Superlative::kLargest},     {"largest", Superlative::kLargest},
      {"smallest", Superlative::kSmallest},   {"tiniest", Superlative::kSmallest},
      {"littlest", Superlative::kSmallest},   {"longest", Superlative::kLongest},
      {"shortest", Superlative::kShortest},   {"tallest", Superlative::kTallest},
      {"highest", Superlative::kTallest},     {"lowest", Superlative::kLowest},
      {"flattest", Superlative::kLowest},     {"leftmost", Superlative::kLeftmost},
      {"rightmost", Superlative::kRightmost}, {"nearest", Superlative::kNearest},
      {"closest", Superlative::kNearest},     {"farthest", Superlative::kFarthest},
      {"furthest", Superlative::kFarthest},
  };
  return *kMap;
}

const std::map<std::string, int>& OrdinalWords() {
  static const auto* kMap = new std::map<std::string, int>{
      {"first", 1}, {"second", 2}, {"third", 3}, {"fourth", 4}, {"fifth", 5},
      {"1st", 1},   {"2nd", 2},    {"3rd", 3},   {"4th", 4},    {"5th", 5},
  };
  return *kMap;
}

const std::map<std::string, Category>& CategoryWords() {
  static const auto* kMap = new std::map<std::string, Category>{
      {"toy", Category::kToys},      {"toys", Category::kToys},    {"block", Category::kBlocks},
      {"blocks", Category::kBlocks}, {"shape", Category::kBlocks}, {"tool", Category::kTools},
      {"tools", Category::kTools},
  };
  return *kMap;
}

const std::set<std::string>& AnyWords() {
  static const auto* kSet = new std::set<std::string>{
      "object", "thing", "item", "one", "something", "anything", "stuff", "it", "piece"};
  return *kSet;
}

const std::set<std::string>& AllWords() {
  static const auto* kSet =
      new std::set<std::string>{"all", "every", "each", "everything", "both", "whole"};
  return *kSet;
}

const std::set<std::string>& TableWords() {
  static const auto* kSet = new std::set<std::string>{"table", "desk", "workspace", "tabletop",
                                                      "scene", "mess", "surface"};
  return *kSet;
}

const std::set<std::string>& ZoneNouns() {
  static const auto* kSet = new std::set<std::string>{
      "zone",      "area",   "region", "bin",         "section", "tray",   "basket",
      "container", "corner", "pile",   "spot",        "box",     "square", "rectangle",
      "patch",     "mat",    "target", "destination", "place"};
  return *kSet;
}

const std::map<std::string, ZoneSide>& SideWords() {
  static const auto* kMap = new std::map<std::string, ZoneSide>{
      {"left", ZoneSide::kLeft},       {"leftmost", ZoneSide::kLeft}, {"right", ZoneSide::kRight},
      {"rightmost", ZoneSide::kRight}, {"middle", ZoneSide::kMiddle}, {"front", ZoneSide::kFront},
      {"near", ZoneSide::kFront},      {"back", ZoneSide::kBack},     {"far", ZoneSide::kBack},
      {"rear", ZoneSide::kBack},
  };
  return *kMap;
}

const std::set<std::string>& DestinationPrepositions() {
  static const auto* kSet = new std::set<std::string>{
      "into", "in", "to", "onto", "on", "inside", "toward", "towards", "with", "at", "over"};
  return *kSet;
}

// Words that carry no object meaning (verbs, determiners, politeness, prepositions).
const std::set<std::string>& StopWords() {
  static const auto* kSet = new std::set<std::string>{
      "a",       "an",        "the",        "this",        "that",        "these",
      "those",   "please",    "can",        "could",       "would",       "will",
      "you",     "me",        "my",         "i",           "we",          "us",
      "its",     "them",      "their",      "there",       "here",        "up",
      "down",    "pick",      "grab",       "take",        "get",         "put",
      "place",   "move",      "bring",      "lift",        "carry",       "hand",
      "give",    "set",       "drop",       "fetch",       "select",      "find",
      "locate",  "choose",    "grasp",      "hold",        "transfer",    "relocate",
      "push",    "and",       "then",       "also",        "now",         "of",
      "from",    "for",       "over",       "onto",        "with",        "thanks",
      "thank",   "kindly",    "just",       "go",          "robot",       "arm",
      "gripper", "which",     "is",         "are",         "be",          "located",
      "sitting", "lying",     "standing",   "placed",      "into",        "in",
      "to",      "on",        "at",         "inside",      "toward",      "towards",
      "let",     "lets",      "want",       "like",        "need",        "some",
      "any",     "other",     "correct",    "proper",      "appropriate", "right",
      "left",    "side",      "front",      "back",        "middle",      "far",
      "rear",    "see",       "seen",       "visible",     "should",      "must",
      "away",    "where",     "belongs",    "belong",      "goes",        "go",
      "own",     "matching",  "respective", "category",    "categories",  "zone",
      "zones",   "area",      "areas",      "region",      "bin",         "tray",
      "basket",  "container", "corner",     "pile",        "spot",        "very",
      "most",    "way",       "quickly",    "carefully",   "gently",      "now",
      "again",   "too",       "as",         "well",        "what",        "do",
      "does",    "thats",     "is",         "it",          "coloured",    "colored",
      "color",   "colour",    "looking",    "looks",       "sized",       "size",
      "shaped",  "one",       "ones",       "out",         "off",         "by",
      "sort",    "pick",      "okay",       "ok",          "hey",         "robot",
      "kind",    "type",      "sorts",      "section",     "square",      "rectangle",
      "patch",   "mat",       "target",     "destination", "single",      "whole",
      "just",    "only",      "currently",  "lying",       "somewhere",   "next",
      "close"};
  return *kSet;
}

const char* const kClassWords[] = {"banana", "duck",     "lego",          "pear",    "teddy",
                                   "cuboid", "cylinder", "semi_cylinder", "ball",    "triangular",
                                   "hammer", "scissors", "screwdriver",   "spatula", "pliers"};

// Every word the parser knows (canonical and synonyms), for spelling correction.
const std::vector<std::string>& Vocabulary() {
  static const auto* kVocab = [] {
    std::set<std::string> words;
    for (const char* w : kClassWords) words.insert(w);
    for (const auto& [w, unused] : WordSynonyms()) words.insert(w);
    for (const auto& [w, unused] : ColourWords()) words.insert(w);
    for (const auto& [w, unused] : SizeWords()) words.insert(w);
    for (const auto& [w, unused] : SuperlativeWords()) words.insert(w);
    for (const auto& [w, unused] : OrdinalWords()) words.insert(w);
    for (const auto& [w, unused] : CategoryWords()) words.insert(w);
    for (const auto& [w, unused] : SideWords()) words.insert(w);
    for (const auto& w : AnyWords()) words.insert(w);
    for (const auto& w : AllWords()) words.insert(w);
    for (const auto& w : TableWords()) words.insert(w);
    for (const auto& w : ZoneNouns()) words.insert(w);
    for (const auto& w : StopWords()) words.insert(w);
    for (const auto& [phrase, unused] : Phrases()) {
      for (const auto& w : phrase) words.insert(w);
    }
    words.erase("semi_cylinder");
    words.insert("semi");
    return new std::vector<std::string>(words.begin(), words.end());
  }();
  return *kVocab;
}

bool InVocabulary(const std::string& w) {
  const auto& v = Vocabulary();
  return std::binary_search(v.begin(), v.end(), w);
}

// Spelling correction: the unique nearest vocabulary word within the allowed distance.
std::optional<std::string> CorrectSpelling(const std::string& w) {
  if (w.size() < 5) return std::nullopt;
  const int max_distance = w.size() >= 8 ? 2 : 1;
  int best = max_distance + 1;
  std::string best_word;
  bool tie = false;
  for (const auto& v : Vocabulary()) {
    if (v.size() < 4 ||
        std::abs(static_cast<int>(v.size()) - static_cast<int>(w.size())) > max_distance) {
      continue;
    }
    const int d = EditDistance(w, v);
    if (d < best) {
      best = d;
      best_word = v;
      tie = false;
    } else if (d == best && v != best_word) {
      tie = true;
    }
  }
  if (best > max_distance || tie) return std::nullopt;
  return best_word;
}

// Lower-cases, splits on anything but letters and digits, corrects spelling and strips
// plurals.
std::vector<Token> Tokenize(std::string_view text) {
  std::vector<Token> tokens;
  std::string current;
  auto flush = [&] {
    if (current.empty()) return;
    Token t{current, false};
    current.clear();
    if (!InVocabulary(t.word)) {
      // Plural endings first ("bananas", "boxes"), then spelling on the whole word and on
      // the stem.
      // Plural endings with a known stem first ("bananas", "boxes"), then spelling on the
      // whole word, then spelling on the stem ("bananass").
      std::optional<std::string> fixed;
      const bool maybe_plural = t.word.size() > 3 && t.word.back() == 's';
      const std::string stem1 = maybe_plural ? t.word.substr(0, t.word.size() - 1) : "";
      const std::string stem2 = maybe_plural && t.word.size() > 4 && t.word.ends_with("es")
                                    ? t.word.substr(0, t.word.size() - 2)
                                    : std::string();
      if (maybe_plural && InVocabulary(stem1)) {
        fixed = stem1;
        t.plural = true;
      } else if (!stem2.empty() && InVocabulary(stem2)) {
        fixed = stem2;
        t.plural = true;
      } else if (auto c = CorrectSpelling(t.word)) {
        fixed = *c;
      } else if (maybe_plural) {
        if (auto c2 = CorrectSpelling(stem1)) {
          fixed = *c2;
          t.plural = true;
        }
      }
      if (fixed) t.word = *fixed;
    } else if (t.word == "toys" || t.word == "blocks" || t.word == "tools") {
      t.plural = true;
    }
    tokens.push_back(t);
  };
  for (char ch : text) {
    const unsigned char c = static_cast<unsigned char>(ch);
    if (std::isalnum(c)) {
      current.push_back(static_cast<char>(std::tolower(c)));
    } else if (c == '\'') {
      // "robot's" → "robots"
    } else {
      flush();
    }
  }
  flush();
  return tokens;
}

// Folds multi-word phrases, preferring the longest match at each position.
std::vector<Token> FoldPhrases(const std::vector<Token>& in) {
  std::vector<Token> out;
  size_t i = 0;
  while (i < in.size()) {
    size_t best_len = 0;
    const std::string* best = nullptr;
    for (const auto& [phrase, canonical] : Phrases()) {
      if (phrase.size() <= best_len || i + phrase.size() > in.size()) continue;
      bool match = true;
      for (size_t k = 0; k < phrase.size(); ++k) {
        if (in[i + k].word != phrase[k]) {
          match = false;
          break;
        }
      }
      if (match) {
        best_len = phrase.size();
        best = &canonical;
      }
    }
    if (best == nullptr) {
      out.push_back(in[i]);
      ++i;
      continue;
    }
    // A canonical phrase may be two words ("tools zone").
    const bool plural = in[i + best_len - 1].plural;
    const size_t space = best->find(' ');
    if (space == std::string::npos) {
      out.push_back({*best, plural});
    } else {
      out.push_back({best->substr(0, space), true});
      out.push_back({best->substr(space + 1), false});
    }
    i += best_len;
  }
  // Single-word synonyms; "toolbox" → "tools zone".
  std::vector<Token> result;
  for (const auto& t : out) {
    auto it = WordSynonyms().find(t.word);
    if (it == WordSynonyms().end()) {
      result.push_back(t);
      continue;
    }
    const size_t space = it->second.find(' ');
    if (space == std::string::npos) {
      result.push_back({it->second, t.plural});
    } else {
      result.push_back({it->second.substr(0, space), true});
      result.push_back({it->second.substr(space + 1), false});
    }
  }
  return result;
}

bool IsRelationToken(const std::string& w) { return !w.empty() && w[0] == '@' && w != "@oneof"; }

SpatialRelation RelationOf(const std::string& w) {
  if (w == "@leftof") return SpatialRelation::kLeftOf;
  if (w == "@rightof") return SpatialRelation::kRightOf;
  if (w == "@near") return SpatialRelation::kNearestTo;
  if (w == "@far") return SpatialRelation::kFarthestFrom;
  if (w == "@behind") return SpatialRelation::kBehind;
  if (w == "@infrontof") return SpatialRelation::kInFrontOf;
  return SpatialRelation::kNone;
}

ObjectClass ClassOfWord(const std::string& w) { return ObjectClassFromName(w); }

// A clause is a destination if it names a zone noun, or only a category ("with the toys").
std::optional<Destination> ParseDestination(const std::vector<Token>& clause) {
  bool has_zone_noun = false;
  Destination dest;
  int content_words = 0;
  for (const auto& t : clause) {
    if (ZoneNouns().count(t.word)) has_zone_noun = true;
    if (auto it = CategoryWords().find(t.word); it != CategoryWords().end()) {
      dest.category = it->second;
      ++content_words;
      continue;
    }
    if (auto it = SideWords().find(t.word); it != SideWords().end()) {
      dest.side = it->second;
      continue;
    }
    if (t.word == "@near" || t.word == "@far") {
      dest.side = t.word == "@near" ? ZoneSide::kFront : ZoneSide::kBack;
      continue;
    }
    if (ZoneNouns().count(t.word) || StopWords().count(t.word)) continue;
    ++content_words;
  }
  if (has_zone_noun &&
      (dest.category != Category::kUnknown || dest.side != ZoneSide::kNone || content_words == 0)) {
    return dest;
  }
  if (!has_zone_noun && dest.category != Category::kUnknown && content_words == 1) return dest;
  return std::nullopt;
}

// Parses one noun phrase. `unknown` receives the first word that looks like an unknown noun.
ObjectReference ParseReference(const std::vector<Token>& clause, bool sort_verb,
                               std::string* unknown) {
  ObjectReference ref;
  bool have_noun = false;
  bool explicit_single = false;
  bool saw_all = false;
  bool saw_table = false;
  std::vector<std::string> unknown_words;
  for (size_t k = 0; k < clause.size(); ++k) {
    const Token& t = clause[k];
    const std::string& w = t.word;
    if (w == "@oneof") {
      explicit_single = true;
      continue;
    }
    if (AllWords().count(w)) {
      saw_all = true;
      if (w == "everything") have_noun = true;
      continue;
    }
    if (auto it = OrdinalWords().find(w); it != OrdinalWords().end()) {
      ref.ordinal = it->second;
      continue;
    }
    if (auto it = ColourWords().find(w); it != ColourWords().end()) {
      ref.colour = it->second;
      continue;
    }
    if (auto it = SuperlativeWords().find(w); it != SuperlativeWords().end()) {
      ref.superlative = it->second;
      continue;
    }
    if (auto it = SizeWords().find(w); it != SizeWords().end()) {
      ref.size = it->second;
      continue;
    }
    if (const ObjectClass c = ClassOfWord(w); c != ObjectClass::kUnknown) {
      if (!have_noun || ref.kind != TargetKind::kClass) {
        ref.kind = TargetKind::kClass;
        ref.object_class = c;
        ref.category = CategoryOf(c);
        // "scissors" and "pliers" are plural in form only.
        if (t.plural && c != ObjectClass::kScissors && c != ObjectClass::kPliers) saw_all = true;
      }
      have_noun = true;
      continue;
    }
    if (auto it = CategoryWords().find(w); it != CategoryWords().end()) {
      if (!have_noun) {
        ref.kind = TargetKind::kCategory;
        ref.category = it->second;
        if (t.plural) saw_all = true;
      }
      have_noun = true;
      continue;
    }
    if (TableWords().count(w)) {
      saw_table = true;
      continue;
    }
    // "the ball on the left": a positional superlative.
    if ((w == "left" || w == "right") && ref.superlative == Superlative::kNone) {
      ref.superlative = w == "left" ? Superlative::kLeftmost : Superlative::kRightmost;
      continue;
    }
    if (AnyWords().count(w)) {
      if (w == "one" && k + 1 < clause.size() && clause[k + 1].word == "of") {
        explicit_single = true;
      }
      continue;
    }
    if (StopWords().count(w) || InVocabulary(w)) continue;
    if (std::all_of(w.begin(), w.end(), [](char c) { return std::isdigit(c); })) continue;
    unknown_words.push_back(w);
  }
  if (!have_noun && !unknown_words.empty()) {
    *unknown = unknown_words.back();
    return ref;
  }
  if (saw_all || (sort_verb && (saw_table || !have_noun))) ref.all = true;
  if (explicit_single || ref.ordinal > 0 || ref.superlative != Superlative::kNone) {
    ref.all = false;
  }
  return ref;
}

std::string DescribeReference(const ObjectReference& r) {
  std::string s;
  switch (r.kind) {
    case TargetKind::kAny:
      s = "any";
      break;
    case TargetKind::kClass:
      s = absl::StrCat("class:", ObjectClassName(r.object_class));
      break;
    case TargetKind::kCategory:
      s = absl::StrCat("category:", CategoryName(r.category));
      break;
  }
  if (r.colour != ColourName::kNone) absl::StrAppend(&s, " colour=", ColourNameString(r.colour));
  if (r.size != SizeAttribute::kNone) absl::StrAppend(&s, " size=", SizeAttributeString(r.size));
  if (r.superlative != Superlative::kNone) {
    absl::StrAppend(&s, " sup=", SuperlativeString(r.superlative));
  }
  if (r.ordinal > 0) absl::StrAppend(&s, " ord=", r.ordinal);
  if (r.all) absl::StrAppend(&s, " all");
  return s;
}

}  // namespace

const char* TaskKindName(TaskKind kind) {
  return kind == TaskKind::kSortTable ? "sort_table" : "pick_and_place";
}

const char* ColourNameString(ColourName c) {
  static constexpr const char* kNames[] = {"none",   "red",  "orange", "yellow", "green", "blue",
                                           "purple", "pink", "brown",  "black",  "white", "grey"};
  const int i = static_cast<int>(c);
  return i >= 0 && i < 12 ? kNames[i] : "none";
}

const char* SizeAttributeString(SizeAttribute s) {
  static constexpr const char* kNames[] = {"none",  "large", "small", "long",
                                           "short", "tall",  "flat"};
  return kNames[static_cast<int>(s)];
}

const char* SuperlativeString(Superlative s) {
  static constexpr const char* kNames[] = {"none",      "largest", "smallest", "longest",
                                           "shortest",  "tallest", "lowest",   "leftmost",
                                           "rightmost", "nearest", "farthest"};
  return kNames[static_cast<int>(s)];
}

const char* SpatialRelationString(SpatialRelation r) {
  static constexpr const char* kNames[] = {"none",          "left_of", "right_of",   "nearest_to",
                                           "farthest_from", "behind",  "in_front_of"};
  return kNames[static_cast<int>(r)];
}

const char* ZoneSideString(ZoneSide s) {
  static constexpr const char* kNames[] = {"none", "left", "right", "middle", "front", "back"};
  return kNames[static_cast<int>(s)];
}

std::string ParsedInstruction::Describe() const {
  std::string s = absl::StrCat("target=", DescribeReference(target.object));
  if (target.relation != SpatialRelation::kNone && target.anchor) {
    absl::StrAppend(&s, " rel=", SpatialRelationString(target.relation),
                    " anchor=", DescribeReference(*target.anchor));
  }
  if (destination) {
    absl::StrAppend(&s, " dest=", CategoryName(destination->category));
    if (destination->side != ZoneSide::kNone) {
      absl::StrAppend(&s, "/", ZoneSideString(destination->side));
    }
  }
  return s;
}

int EditDistance(std::string_view a, std::string_view b) {
  const size_t n = a.size();
  const size_t m = b.size();
  std::vector<std::vector<int>> d(n + 1, std::vector<int>(m + 1));
  for (size_t i = 0; i <= n; ++i) d[i][0] = static_cast<int>(i);
  for (size_t j = 0; j <= m; ++j) d[0][j] = static_cast<int>(j);
  for (size_t i = 1; i <= n; ++i) {
    for (size_t j = 1; j <= m; ++j) {
      const int cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) {
        d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
      }
    }
  }
  return d[n][m];
}

absl::StatusOr<ParsedInstruction> ParseInstruction(std::string_view text) {
  constexpr size_t kMaxChars = 512;
  if (text.size() > kMaxChars) {
    return absl::InvalidArgumentError(
        absl::StrCat("instruction is too long: ", text.size(), " chars > ", kMaxChars));
  }
  const std::vector<Token> tokens = FoldPhrases(Tokenize(text));
  if (tokens.empty()) return absl::InvalidArgumentError("instruction is empty");

  ParsedInstruction out;
  out.text = std::string(text);
  std::vector<std::string> words;
  for (const auto& t : tokens) words.push_back(t.word);
  out.normalized = absl::StrJoin(words, " ");

  // Destination: the last preposition whose remainder reads as a zone.
  size_t target_end = tokens.size();
  for (size_t i = tokens.size(); i-- > 0;) {
    if (!DestinationPrepositions().count(tokens[i].word)) continue;
    const std::vector<Token> rest(tokens.begin() + i + 1, tokens.end());
    if (auto dest = ParseDestination(rest)) {
      // "in its zone": no category nor side named, so the object's own category.
      if (dest->category != Category::kUnknown || dest->side != ZoneSide::kNone) {
        out.destination = *dest;
      }
      target_end = i;
      break;
    }
  }
  const std::vector<Token> target(tokens.begin(), tokens.begin() + target_end);
  bool sort_verb = false;
  for (const auto& t : target) sort_verb |= t.word == "sort";

  // Relation: split the target clause into head and anchor.
  size_t rel = target.size();
  for (size_t i = 0; i < target.size(); ++i) {
    if (IsRelationToken(target[i].word)) {
      rel = i;
      break;
    }
  }
  const std::vector<Token> head(target.begin(), target.begin() + rel);
  std::string unknown;
  out.target.object = ParseReference(head, sort_verb, &unknown);
  if (!unknown.empty()) {
    return absl::NotFoundError(absl::StrCat(
        "unknown object '", unknown, "' in instruction \"", std::string(text),
        "\"; known objects: banana, duck, lego, pear, teddy, cuboid, cylinder, semi_cylinder, "
        "ball, triangular, hammer, scissors, screwdriver, spatula, pliers"));
  }
  if (rel < target.size()) {
    out.target.relation = RelationOf(target[rel].word);
    const std::vector<Token> anchor(target.begin() + rel + 1, target.end());
    out.target.anchor = ParseReference(anchor, false, &unknown);
    if (!unknown.empty()) {
      return absl::NotFoundError(absl::StrCat("unknown anchor object '", unknown,
                                              "' in instruction \"", std::string(text), "\""));
    }
    out.target.anchor->all = false;
    // A relation picks one object unless "all ... left of" was said.
  }
  // Only an unrestricted "every object" sorts: the loop's sort visits every object outside
  // its zone, so "all the balls" or "every object left of the duck" would sort too much.
  const ObjectReference& object = out.target.object;
  if (object.all && object.kind == TargetKind::kAny &&
      out.target.relation == SpatialRelation::kNone) {
    out.kind = TaskKind::kSortTable;
  }
  return out;
}

TaskIntent IntentOf(const ParsedInstruction& parsed) {
  TaskIntent intent;
  intent.kind = parsed.kind;
  if (parsed.target.object.kind == TargetKind::kClass) {
    intent.target_class = parsed.target.object.object_class;
  }
  if (parsed.destination && parsed.destination->category != Category::kUnknown) {
    intent.destination_zone = CategoryName(parsed.destination->category);
  }
  return intent;
}

TaskIntent ReadTaskIntent(std::string_view instruction) {
  absl::StatusOr<ParsedInstruction> parsed = ParseInstruction(instruction);
  if (!parsed.ok()) return TaskIntent{};
  return IntentOf(*parsed);
}

}  // namespace clasp::language
